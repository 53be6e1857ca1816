"""``scripts/evaluate.py``: the command line as :class:`hopnewton.eval.settings.EvalArgs` and ``main``, which runs
:func:`hopnewton.eval.evaluate.evaluate` (or :func:`hopnewton.eval.compare.compare`) and prints its summary."""

from __future__ import annotations

import argparse
from pathlib import Path

from hopnewton import REPO_ROOT
from hopnewton.eval.evaluate import evaluate, report_lines
from hopnewton.eval.policies import BUILTIN_POLICIES
from hopnewton.eval.settings import (
    DEFAULT_STEP_TIME,
    DEFAULT_VX,
    DEFAULT_Z,
    GRID_HEIGHTS,
    GRID_SPEEDS,
    SWEEP_SPEEDS,
    EvalArgs,
    EvalError,
)
from hopnewton.util.cli import ArgumentParser
from hopnewton.util.outputs import fresh_dir


def parse_args(argv: list[str] | None = None) -> EvalArgs:
    """The command line as ``EvalArgs``: every default is the dataclass's; the parser fills only what was given."""
    d = EvalArgs
    p = ArgumentParser(
        description="Evaluate a hopping policy or baseline: metrics.json and the paper's figures.",
        epilog="Examples: --checkpoint logs/hop_forward/RUN/model_300.pt --vx 1.5 --z 0.4 | --policy hover "
        "| --checkpoint RUN --sweep | --compare RUN_A/model_300.pt RUN_B/model_300.pt hover",
        argument_default=argparse.SUPPRESS,
    )
    src = p.add_mutually_exclusive_group()
    src.add_argument("--checkpoint", help="model_*.pt, exported policy.pt, or a run directory")
    src.add_argument("--policy", choices=BUILTIN_POLICIES, help="built-in baseline: zero (passive) or hover")
    src.add_argument("--compare", nargs="+", metavar="X", help="checkpoints, zero/hover or metrics.json")
    p.add_argument("--task", help="task for the env config (default: the checkpoint's, else hop_forward)")
    p.add_argument("--vx", type=float, help=f"commanded forward speed [m/s] (default {DEFAULT_VX})")
    p.add_argument("--z", type=float, help=f"target apex height [m] (default {DEFAULT_Z})")
    p.add_argument("--num-envs", type=int, help=f"parallel trials (default {d.num_envs})")
    p.add_argument("--duration", dest="duration_s", type=float, help=f"rollout length [s] (default {d.duration_s:g})")
    p.add_argument("--seed", type=int, help=f"default {d.seed}")
    p.add_argument("--device", help=f"Warp/torch device: cpu or cuda:K (default {d.device})")
    p.add_argument("--mass-scale", type=float, help="body mass scale of every env (default 1)")
    phys = p.add_mutually_exclusive_group()
    phys.add_argument("--restitution", type=float, help="nominal foot restitution e in [0, 1) (default 0: plastic)")
    phys.add_argument("--contact-dampratio", type=float, help="foot contact damping ratio (default 1)")
    p.add_argument("--randomize", action="store_true", help="keep the task's domain randomization")
    p.add_argument("--sweep", action="store_true", help="tracking across speeds (--trials envs per speed)")
    p.add_argument("--sweep-speeds", type=float, nargs="+", metavar="V", help=f"default {SWEEP_SPEEDS}")
    p.add_argument("--trials", type=int, help=f"envs per speed (--sweep) or per cell (--grid) (default {d.trials})")
    p.add_argument("--grid", action="store_true", help="command grid: --trials envs per (v_x,cmd, z_tgt) cell")
    p.add_argument("--grid-speeds", type=float, nargs="+", metavar="V", help=f"grid v_x,cmd (default {GRID_SPEEDS})")
    p.add_argument("--grid-heights", type=float, nargs="+", metavar="Z", help=f"grid z_tgt (default {GRID_HEIGHTS})")
    p.add_argument(
        "--step", type=float, nargs=2, metavar=("V0", "V1"), help="command step V0 -> V1 [m/s] at --step-time"
    )
    p.add_argument(
        "--step-time",
        dest="step_time_s",
        type=float,
        help=f"time of the command step [s] (default {DEFAULT_STEP_TIME})",
    )
    p.add_argument(
        "--transient-fraction", type=float, help=f"discarded leading fraction (default {d.transient_fraction})"
    )
    p.add_argument("--allow-out-of-range", action="store_true", help="warn instead of refusing such commands")
    p.add_argument("--out", type=Path, help="output directory (default: a new out/eval/<YYYY-mm-dd_HH-MM-SS>/)")
    p.add_argument("--overwrite", action="store_true", help="write into --out even if it is not empty")
    p.add_argument(
        "--no-figures", dest="figures", action="store_false", help="write metrics.json and trajectory.npz only"
    )
    p.add_argument("--no-progress", dest="progress", action="store_false", help="no progress bar on stderr")
    p.add_argument("--record", type=Path, help="also write a video (.mp4 or .gif) of one env")
    p.add_argument("--record-fps", type=float, help=f"video frame rate (default {d.record_fps:g}, real time)")
    p.add_argument("--record-env", type=int, help=f"which env the video shows (default {d.record_env})")
    given = vars(p.parse_args(argv))
    if not {"checkpoint", "policy", "compare"} & given.keys():
        p.error("one of --checkpoint, --policy or --compare is required")
    for flag, key, needs in (
        ("--grid-speeds", "grid_speeds", "grid"),
        ("--grid-heights", "grid_heights", "grid"),
        ("--step-time", "step_time_s", "step"),
    ):
        if key in given and not given.get(needs):
            raise EvalError(f"{flag} needs --{needs}")
    for key in ("sweep_speeds", "grid_speeds", "grid_heights", "step"):  # the dataclass keeps tuples
        if key in given:
            given[key] = tuple(given[key])
    given.setdefault("out", fresh_dir(REPO_ROOT / "out" / "eval"))
    return EvalArgs(**given)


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
