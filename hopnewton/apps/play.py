"""``scripts/play.py``: the command line as :class:`hopnewton.eval.play.PlayArgs` and ``main``, which plays the
policy live (:func:`hopnewton.eval.play.live`) or records it (:func:`hopnewton.eval.play.record`)."""

from __future__ import annotations

from pathlib import Path

from hopnewton.eval.play import KEYS, VIEWERS, PlayArgs, live, record
from hopnewton.eval.settings import EvalError
from hopnewton.util.cli import ArgumentParser


def parse_args(argv: list[str] | None = None) -> PlayArgs:
    p = ArgumentParser(
        description="Play a hopping policy in Newton's viewer and steer it, or record a video of it.",
        epilog=f"Keys: {KEYS}. Examples: --checkpoint models/hop_forward/model_1199.pt | ... --record out/hop.mp4",
    )
    p.add_argument("--checkpoint", required=True, help="model_*.pt, exported policy.pt / .onnx, or a run directory")
    p.add_argument("--task", default=None, help="task for the env config (default: the checkpoint's)")
    p.add_argument("--num-envs", type=int, default=1, help="hoppers side by side (default 1)")
    p.add_argument("--device", default="cpu", help="Warp/torch device: cpu or cuda:K")
    p.add_argument("--viewer", choices=VIEWERS, default="gl", help="live viewer (default gl: a window)")
    p.add_argument("--vx", type=float, default=None, help="initial v_x,cmd [m/s] (default 1.5, clamped into range)")
    p.add_argument("--z", type=float, default=None, help="initial z_tgt [m] (default 0.4)")
    p.add_argument(
        "--duration", dest="duration_s", type=float, default=None, help="seconds (live: until closed; recorded: 10)"
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--record", type=Path, default=None, help="render offscreen into this .mp4 or .gif instead")
    p.add_argument("--fps", type=float, default=30.0, help="video frame rate (default 30, real time)")
    p.add_argument("--width", type=int, default=None, help="pixels (default 1280 live, 640 recorded)")
    p.add_argument("--height", type=int, default=None, help="pixels (default 720 live, 360 recorded)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --record file")
    return PlayArgs(**vars(p.parse_args(argv)))  # one flag per field, the same names (--duration: duration_s)


def main(argv: list[str] | None = None) -> int:
    from hopnewton import quiet_warp
    from hopnewton.eval.render import RenderError
    from hopnewton.physics.asset import AssetError
    from hopnewton.util.cli import run_cli
    from hopnewton.util.outputs import OutputError

    def body():
        args = parse_args(argv)
        for name, v in (("--width", args.width), ("--height", args.height)):
            if v is not None and not 16 <= v <= 8192:
                raise EvalError(f"{name} must be in [16, 8192], got {v}")
        quiet_warp()
        if args.record is not None:
            from hopnewton.eval.evaluate import summary_line

            m, out = record(args)
            v = m["video"]
            print(f"[hopnewton] {m['policy']['label']}: {summary_line(m)}")
            print(f"[hopnewton] wrote {v['path']}: {v['frames']} frames at {v['fps']:g} fps; metrics in {out}")
        else:
            done = live(args)
            print(f"[hopnewton] {done['steps']} steps, mean power of env 0 {done['mean_power_w']:.2f} W")

    return run_cli(body, (EvalError, AssetError, OutputError, RenderError))
