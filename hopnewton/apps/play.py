"""``scripts/play.py``: the command line as :class:`hopnewton.eval.play.PlayArgs` and ``main``, which plays the
policy live (:func:`hopnewton.eval.play.live`) or records it (:func:`hopnewton.eval.play.record`)."""

from __future__ import annotations

from hopnewton.eval.play import KEYS, PlayArgs, live, record
from hopnewton.eval.settings import EvalError
from hopnewton.util.cli import parse


def parse_args(argv: list[str] | None = None) -> PlayArgs:
    """The command line as ``PlayArgs`` (its fields are the flags, their docstrings the help)."""
    description = (
        "Play a hopping policy in Newton's viewer and steer it, or record a video of it. "
        f"Keys: {KEYS}. Examples: --checkpoint models/hop_forward/model_1199.pt | ... --record out/hop.mp4"
    )
    return parse(PlayArgs, argv, description=description)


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
