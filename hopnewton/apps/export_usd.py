"""``scripts/export_usd.py``: the command line as ``ExportArgs``, the rollout (as ``evaluate`` does: fixed command,
no randomization) and the stage written by one of the two writers of :mod:`hopnewton.eval.usd` (``--writer
hopnewton``, the default: :mod:`hopnewton.eval.usd.writer`; ``--writer newton``: Newton's ViewerUSD,
:mod:`hopnewton.eval.usd.newton_writer`), plus a matplotlib still."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import numpy as np
from tyro.conf import arg

from hopnewton.eval.rollout import Trajectory
from hopnewton.eval.settings import POLICY_SOURCE, BuiltinPolicy, Duration, EvalError, RolloutArgs
from hopnewton.eval.usd.writer import STILL_SUFFIXES, SampledFrames, Writer, render_still, sample_frames, write_stage
from hopnewton.physics.sim import SimConfig
from hopnewton.util.cli import parse


@dataclass(kw_only=True)
class ExportArgs(RolloutArgs):
    """Roll out a policy and write a time-sampled USD stage (+ a PNG still): what one ``scripts/export_usd.py`` call
    does."""

    checkpoint: Annotated[str | None, POLICY_SOURCE, arg(metavar="PATH")] = None
    """model_*.pt, exported policy.pt, or a run directory."""
    policy: Annotated[BuiltinPolicy | None, POLICY_SOURCE] = None
    """Built-in baseline instead of a checkpoint: zero (passive) or hover."""
    out: Path
    """Output stage: .usda (text), .usdc or .usd (binary)."""
    num_envs: int = 2
    duration_s: Duration = 5.0
    """Rollout length [s]."""
    fps: float = 60.0
    """Frames per second of the stage (its timeCodesPerSecond), at most the control rate."""
    spacing_m: Annotated[float, arg(name="spacing", metavar="M")] = 0.5
    """Sideways (y) distance between envs [m]."""
    still: Path | None = None
    """PNG still (default: next to the USD file, <stem>_still.png); 'none' to skip."""
    allow_out_of_range: bool = False
    """Run commands outside the policy's training range (with a warning) instead of refusing."""
    progress: bool = True
    """A progress bar on stderr; --no-progress shows none."""
    overwrite: bool = False
    """Replace an existing ``out`` / ``still``; without it an existing file is refused."""
    writer: Writer = "hopnewton"
    """Who writes the hopper: hopnewton (the asset's prims, :mod:`hopnewton.eval.usd.writer`) or newton (Newton's
    ViewerUSD, :mod:`hopnewton.eval.usd.newton_writer`)."""


def parse_args(argv: list[str] | None = None) -> ExportArgs:
    """The command line as ``ExportArgs``; ``--still`` not given: ``<out stem>_still.png``, ``none``: no still."""
    args = parse(ExportArgs, argv)
    if args.still is None:
        args.still = args.out.with_name(args.out.stem + "_still.png")
    elif str(args.still) == "none":
        args.still = None
    return args


def check_outputs(args: ExportArgs) -> None:
    """The stage and the still can be written (and may be replaced), before anything is rolled out; EvalError."""
    from hopnewton.util.outputs import OutputError, check_output_file

    if args.out.suffix not in (".usd", ".usda", ".usdc"):
        raise EvalError(f"--out must end in .usd, .usda or .usdc, got {args.out.name}")
    if args.still is not None and args.still.suffix.lower() not in STILL_SUFFIXES:
        raise EvalError(f"--still must end in {', '.join(STILL_SUFFIXES)} (or be 'none'), got {args.still.name}")
    if args.still is not None and args.still.resolve() == args.out.resolve():
        raise EvalError("--still and --out name the same file")
    if not 0 <= args.seed < 2**31:
        raise EvalError(f"--seed must be in [0, 2^31), got {args.seed}")
    try:
        check_output_file(args.out, args.overwrite, "--out")
        if args.still is not None:
            check_output_file(args.still, args.overwrite, "--still")
    except OutputError as exc:
        raise EvalError(str(exc)) from None


def export(args: ExportArgs) -> tuple[SampledFrames, Trajectory]:
    """Roll out (as ``evaluate`` does: fixed command, no randomization) and write the stage and the still."""

    from hopnewton.eval import evaluate as ev
    from hopnewton.eval.rollout import ProgressBar, rollout

    check_outputs(args)
    if not (args.fps > 0 and math.isfinite(args.fps)):
        raise EvalError(f"--fps must be positive, got {args.fps}")
    max_fps = 1.0 / SimConfig().control_dt_s  # frames show recorded control steps: more would repeat them
    if args.fps > max_fps:
        raise EvalError(f"--fps must be at most the control rate, {max_fps:g} Hz, got {args.fps:g}")
    if not (args.spacing_m >= 0 and math.isfinite(args.spacing_m)):
        raise EvalError(f"--spacing must be a finite number >= 0, got {args.spacing_m}")
    eargs = args.eval_args(
        checkpoint=args.checkpoint,
        policy=args.policy,
        allow_out_of_range=args.allow_out_of_range,
        out=args.out.parent,
        figures=False,
        progress=args.progress,
    )
    source, vx, z = ev.single_command(eargs, args.checkpoint or args.policy)
    env_cfg, steps, env, policy = ev.prepare(eargs, source, args.num_envs, (vx, vx), z, record_body_q=True)
    bar = ProgressBar(steps, f"{source.label} ", enabled=args.progress)
    traj = rollout(env, policy, steps, np.full(args.num_envs, vx), np.full(args.num_envs, z), True, bar)
    frames = sample_frames(traj, args.fps, args.spacing_m)
    info = {"policy": source.label, "task": source.task, "vxCmd": vx, "zTgt": z, "seed": args.seed}
    if args.writer == "newton":
        from hopnewton.eval.usd.newton_writer import write_stage_newton

        frames = write_stage_newton(frames, traj, args.out, env_cfg.sim.asset, info, args.spacing_m)
    else:
        write_stage(frames, traj, args.out, env_cfg.sim.asset, info)
    if args.still is not None:
        render_still(
            frames,
            env_cfg.sim.asset,
            args.still,
            f"{source.label}: v_x,cmd {vx:g} m/s, z_tgt {z:g} m, {args.duration_s:g} s (side view of Env_0)",
        )
    return frames, traj


def main(argv: list[str] | None = None) -> int:
    from hopnewton import quiet_warp
    from hopnewton.physics.asset import AssetError
    from hopnewton.util.cli import run_cli

    def body():
        args = parse_args(argv)
        quiet_warp()
        frames, _ = export(args)
        n_frames, n = frames.body_pos.shape[:2]
        print(f"[hopnewton] wrote {args.out} ({args.writer}): {n} envs, {n_frames} frames at {frames.fps:g} fps")
        if args.still is not None:
            print(f"[hopnewton] wrote {args.still}")

    return run_cli(body, (EvalError, AssetError))
