"""Where the per-step velocity kernel puts a hopping policy's mean speed, against where the stride term puts it.

For each rollout (``scripts/evaluate.py --out DIR`` writes ``DIR/trajectory.npz``), it takes the forward speed of
every step after the first 30 % (what evaluation discards), removes each env's mean and finds the mean speed that
maximizes each reward for that within-stride profile: the per-step kernel mean_k exp(-(v_k - cmd)^2 / sigma^2), and
the stride term, a kernel of the stride's mean (best at the mean). It prints the speed in flight and in stance too.

    python scripts/evaluate.py --checkpoint models/hop_forward/model_1199.pt --vx 1.5 --z 0.4 --num-envs 16 \
        --duration 10 --out /tmp/ev15 --no-figures
    python docs/runs/recipe_sweep/s10/stride_bias.py /tmp/ev15/trajectory.npz [--sigma 0.35]
"""

from __future__ import annotations

import argparse

import numpy as np


def best_mean_offset(deviation: np.ndarray, sigma: float) -> float:
    """The offset m of the mean speed from the command that maximizes mean(exp(-(deviation + m)^2 / sigma^2)), on a
    1-mm/s grid over +-0.5 m/s (``deviation``: each step's speed minus its env's mean)."""
    grid = np.linspace(-0.5, 0.5, 1001)
    scores = [np.mean(np.exp(-((deviation + m) ** 2) / sigma**2)) for m in grid]
    return float(grid[int(np.argmax(scores))])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("trajectories", nargs="+", help="trajectory.npz files of scripts/evaluate.py")
    ap.add_argument("--sigma", type=float, default=0.35, help="the kernel width sigma_v [m/s]")
    args = ap.parse_args()
    for path in args.trajectories:
        d = np.load(path)
        start = int(0.3 * d["lin_vel_w"].shape[0])
        v = d["lin_vel_w"][start:, :, 0]
        cmd = float(np.median(d["v_x_cmd"][start:]))
        stance = d["contact"][start:] != 0
        dev = (v - v.mean(axis=0)).ravel()
        m = best_mean_offset(dev, args.sigma)
        print(
            f"{path}: command {cmd:.2f} m/s | mean {v.mean():.3f}, median {np.median(v):.3f} m/s | flight "
            f"{v[~stance].mean():.3f}, stance {v[stance].mean():.3f} m/s ({stance.mean():.0%} of the steps) | best "
            f"mean for the per-step kernel (sigma {args.sigma:g}): command {m:+.3f} m/s; for the stride term: "
            "command +0.000 m/s"
        )


if __name__ == "__main__":
    main()
