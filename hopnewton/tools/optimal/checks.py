"""``scripts/optimal_hop.py --check``: the evidence behind docs/OPTIMAL.md's gradient and contact statements.

1. The tape gradient against central finite differences (steps 1e-3 and 1e-2) on the two test configurations
   (tests/test_optimal.py): 100 ms of pitching flight, and a whole low hop with touchdown, stance and liftoff.
2. Unpowered drops, differentiable rollout against the MuJoCo replay: vertical from 0.4, 0.55 and 0.65 m (from
   0.55 m on the body hits the leg's end-stop), and from 0.4 m leaning back 0.2 rad at 0.5 m/s (the foot lands
   ahead of the body, the hop bounces back).
"""

from __future__ import annotations

import numpy as np

from hopnewton.physics.rotations import euler_zyx
from hopnewton.tools.optimal.problem import HopSolution, gradient_check, to_params, weights
from hopnewton.tools.optimal.replay import replay
from hopnewton.tools.optimal.tape import HopTape, TapeConfig

GRADIENT_CASES = (
    # name, n_ctrl, apex z [m], v_x [m/s], (front, back) throttle sqrt, apex state, coordinates (offsets), mu
    ("flight 100 ms", 10, 0.4, 0.5, (0.5, 0.35), (-0.15, 0.5, 0.5, 0.4, 0.3), (1, 6, 13, 20, 21, 22, 23), 3.0),
    ("hop 0.2 m, 0.3 m/s", 36, 0.2, 0.3, (0.45, 0.35), (-0.15, 0.1, 0.3, 0.4, 0.3), (1, 18, 21, 56, 72, 74), 0.3),
)


def gradient_table(device: str = "cpu") -> list[dict]:
    rows = []
    for name, n, z, vx, (front, back), state, indices, mu in GRADIENT_CASES:
        tape = HopTape(n, z, vx, TapeConfig(device=device))
        x = np.concatenate([np.full(n, front), np.full(n, back), state])
        fine = gradient_check(tape, x, indices, mu=mu, step=1e-3)
        coarse = gradient_check(tape, x, indices, mu=mu, step=1e-2)
        for a, b in zip(fine, coarse, strict=True):
            rows.append({"case": name, **a, "fd_coarse": b["fd"]})
    return rows


def drop_table(device: str = "cpu") -> list[dict]:
    """Zero throttle from an apex: the two simulators' rebound apex, and x and pitch at the end."""
    rows = []
    cases = (
        ("vertical from 0.4 m", 0.4, 0.0, 0.0, 60),
        ("vertical from 0.55 m", 0.55, 0.0, 0.0, 70),
        ("vertical from 0.65 m", 0.65, 0.0, 0.0, 75),
        ("from 0.4 m, leaning 0.2 rad, 0.5 m/s", 0.4, 0.5, -0.2, 45),
    )
    for name, z, vx, pitch, n in cases:
        tape = HopTape(n, z, vx, TapeConfig(device=device))
        x = np.concatenate([np.zeros(2 * n), [pitch, 0.0, vx, 0.0, 0.0]])
        loss, _ = tape.evaluate(to_params(x, n), weights(1.0))
        out = tape.readout()
        sol = HopSolution(vx, z, n, x, 0.0, out["residual"], 0.0, loss, 1, 0.0)
        rep = replay(sol, hops=1, device=device)
        q = out["joint_q"]
        k = len(q) - 1  # the end of the rollout, t = n x 10 ms
        rows.append(
            {
                "case": name,
                "t_s": k * 1e-3,
                "rebound_apex_tape_m": float(q[int(np.argmin(q[:, 2])) :, 2].max()),
                "rebound_apex_mujoco_m": float(rep["pos_w"][int(np.argmin(rep["pos_w"][:, 2])) :, 2].max()),
                "x_tape_m": float(q[k, 0]),
                "x_mujoco_m": float(rep["pos_w"][k - 1, 0]),
                "pitch_tape_rad": float(euler_zyx(q[k, 3:7])[1]),
                "pitch_mujoco_rad": float(rep["pitch"][k - 1]),
            }
        )
    return rows


def print_checks(device: str = "cpu") -> None:
    print("| case | coordinate | tape | FD (step 1e-3) | FD (step 1e-2) | tape / FD(1e-3) - 1 | tape / FD(1e-2) - 1 |")
    print("|---|---|---|---|---|---|---|")
    for r in gradient_table(device):
        err = [100 * (r["tape"] / f - 1.0) if f else float("nan") for f in (r["fd"], r["fd_coarse"])]
        fd = f"{r['fd']:.4g} | {r['fd_coarse']:.4g}"
        print(f"| {r['case']} | {r['name']} | {r['tape']:.4g} | {fd} | {err[0]:+.1f} % | {err[1]:+.1f} % |")
    print()
    print("| unpowered drop | rebound apex tape / MuJoCo [m] | x at the end [m] | pitch at the end [rad] |")
    print("|---|---|---|---|")
    for r in drop_table(device):
        print(
            f"| {r['case']} (end {r['t_s']:.2f} s) | "
            f"{r['rebound_apex_tape_m']:.4f} / {r['rebound_apex_mujoco_m']:.4f} | "
            f"{r['x_tape_m']:.4f} / {r['x_mujoco_m']:.4f} | {r['pitch_tape_rad']:.3f} / {r['pitch_mujoco_rad']:.3f} |"
        )
