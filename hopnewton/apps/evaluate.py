"""``scripts/evaluate.py``: the command line as :class:`hopnewton.eval.settings.EvalArgs` and ``main``, which runs
:func:`hopnewton.eval.evaluate.evaluate` (or :func:`hopnewton.eval.compare.compare`) and prints its summary."""

from __future__ import annotations

from hopnewton import REPO_ROOT
from hopnewton.eval.evaluate import evaluate, report_lines
from hopnewton.eval.settings import EvalArgs, EvalError
from hopnewton.util.cli import given, parse
from hopnewton.util.outputs import fresh_dir

DESCRIPTION = (
    "Evaluate a hopping policy or baseline: metrics.json and the paper's figures. Examples: --checkpoint "
    "logs/hop_forward/RUN/model_300.pt --vx 1.5 --z 0.4 | --policy hover | --checkpoint RUN --sweep | --compare "
    "RUN_A/model_300.pt RUN_B/model_300.pt hover"
)


def parse_args(argv: list[str] | None = None) -> EvalArgs:
    """The command line as ``EvalArgs`` (its fields are the flags, their docstrings the help); the default --out is a
    new out/eval/<time>/."""
    args = parse(EvalArgs, argv, description=DESCRIPTION, default=EvalArgs(out=fresh_dir(REPO_ROOT / "out" / "eval")))
    for flag, needs in (("--grid-speeds", "--grid"), ("--grid-heights", "--grid"), ("--step-time", "--step")):
        if given(flag, argv) and not given(needs, argv):
            raise EvalError(f"{flag} needs {needs}")
    return args


def main(argv: list[str] | None = None) -> int:
    from hopnewton import quiet_warp
    from hopnewton.physics.asset import AssetError
    from hopnewton.util.cli import run_cli
    from hopnewton.util.outputs import OutputError, check_output_dir

    def body():
        args = parse_args(argv)
        check_output_dir(args.out, args.overwrite)
        quiet_warp()
        if args.compare:
            from hopnewton.eval.compare import compare

            print(compare(args), end="")
            print(f"[hopnewton] wrote {args.out / 'comparison.md'}")
        else:
            metrics = evaluate(args)
            print("\n".join(report_lines(metrics, args.out)))

    return run_cli(body, (EvalError, AssetError, OutputError))
