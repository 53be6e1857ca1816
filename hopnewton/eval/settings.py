"""The settings of an evaluation: ``EvalArgs`` (one field per ``scripts/evaluate.py`` flag, with its help and its
default; the parser is :func:`hopnewton.apps.evaluate.parse_args`) and ``RolloutArgs``, the part play.py and
export_usd.py share; the checks that need no policy, ``EvalError``, the record sizes,
the grid constants and ``MIN_HOP_HZ``."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Annotated, Literal

from tyro.conf import Suppress, arg, create_mutex_group

from hopnewton import REPO_ROOT
from hopnewton.util.cli import nargs

GRID_SPEEDS = (0.0, 0.5, 1.0, 1.5, 2.0)  # v_x,cmd [m/s] of the command grid (--grid)
GRID_HEIGHTS = (0.35, 0.5, 0.65)  # z_tgt [m]
MIN_HOP_HZ = 1.0  # a policy "hops" at this hop frequency or more (a grid cell, the end-of-run summary)


RECORD_BYTES_PER_ENV_STEP = 400
"""Host bytes one env's control step costs a rollout: ~185 B recorded (:class:`Trajectory`: 8 state and 9 step
arrays of float32, the commands in float64), held twice while ``np.stack`` joins the per-step copies."""


BODY_Q_BYTES_PER_ENV_STEP = 112
"""And with ``body_q`` (2 x 7 float32, twice)."""


class EvalError(RuntimeError):
    """A user error: printed as one line, exit status 2."""


DEFAULT_VX = 1.5  # the paper's Fig. 3 / Fig. 4 command


DEFAULT_Z = 0.4


SWEEP_SPEEDS = (0.5, 1.0, 1.5, 2.0)


DEFAULT_STEP_TIME = 3.0  # [s] of --step


BuiltinPolicy = Literal["zero", "hover"]
"""The built-in baselines (``hopnewton.eval.policies``): zero (passive) or hover."""


Duration = Annotated[float, arg(name="duration", metavar="S")]  # duration_s: the flag --duration


POLICY_SOURCE = create_mutex_group(required=True, title="the policy (one of)")
FOOT_CONTACT = create_mutex_group(required=False, title="the foot contact (at most one of)")


@dataclass
class RolloutArgs:
    """The options evaluate.py, play.py and export_usd.py share: the env config, the command, the size, the seed and
    the device of one rollout (:meth:`eval_args` makes the evaluation of it)."""

    task: str | None = None
    """Task whose env config is used; default: the checkpoint's, or hop_forward for the baselines."""
    vx: float | None = None
    """Commanded forward speed [m/s]; default 1.5 (clamped into the policy's training range)."""
    z: float | None = None
    """Target apex height [m]; default 0.4 (clamped into the training range)."""
    num_envs: int = 10
    """Parallel trials (different initial states)."""
    duration_s: Duration = 10.0
    """Rollout length [s]."""
    seed: int = 0
    """Seed of torch and of the envs' initial states, in [0, 2^31)."""
    device: str = "cpu"
    """Warp/torch device: cpu or cuda:K."""

    def eval_args(self, **settings) -> EvalArgs:
        """The evaluation of this rollout: these fields, with ``settings`` (EvalArgs fields) on top."""
        return EvalArgs(**{f.name: getattr(self, f.name) for f in fields(RolloutArgs)} | settings)


@dataclass
class EvalArgs(RolloutArgs):
    """What one ``scripts/evaluate.py`` call does (the CLI flags, one field each; the parser is
    :func:`hopnewton.apps.evaluate.parse_args`)."""

    checkpoint: Annotated[str | None, POLICY_SOURCE, arg(metavar="PATH")] = None
    """model_*.pt, exported policy.pt, or a run directory."""
    policy: Annotated[BuiltinPolicy | None, POLICY_SOURCE] = None
    """Built-in baseline instead of a checkpoint: zero (passive) or hover."""
    compare: Annotated[tuple[str, ...], POLICY_SOURCE, nargs(str, metavar="X")] = ()
    """Policies (checkpoints, zero, hover) or metrics.json files to compare; the first is the reference."""
    mass_scale: float | None = None
    """Body mass (and inertia) scale of every env; None keeps 1 (or the randomized values)."""
    restitution: Annotated[float | None, FOOT_CONTACT] = None
    """Nominal foot-ground restitution e in [0, 1) (default 0: plastic), mapped to a contact damping ratio by
    restitution_to_dampratio."""
    contact_dampratio: Annotated[float | None, FOOT_CONTACT] = None
    """MuJoCo contact damping ratio of the foot (default 1: a plastic impact; lower is bouncier)."""
    randomize: bool = False
    """Keep the task's domain randomization (mass, contact damping, motor gains)."""
    sweep: bool = False
    """Tracking across speeds: ``trials`` envs per speed in ``sweep_speeds``, one batched run."""
    sweep_speeds: Annotated[tuple[float, ...], nargs(float, metavar="V")] = SWEEP_SPEEDS
    """Commanded speeds of --sweep [m/s]."""
    trials: int = 10
    """Envs per speed in a sweep, per cell in a grid."""
    grid: bool = False
    """Command grid: ``trials`` envs per cell (v_x,cmd, z_tgt) of grid_speeds x grid_heights, one batched run."""
    grid_speeds: Annotated[tuple[float, ...], nargs(float, metavar="V")] = GRID_SPEEDS
    """v_x,cmd of the --grid cells [m/s]."""
    grid_heights: Annotated[tuple[float, ...], nargs(float, metavar="Z")] = GRID_HEIGHTS
    """z_tgt of the --grid cells [m]."""
    step: Annotated[tuple[float, float] | None, nargs(float, 2, "V0 V1")] = None
    """A command step: every env is commanded V0 until ``step_time_s``, then V1 [m/s] (z at ``z``)."""
    step_time_s: Annotated[float, arg(name="step-time")] = DEFAULT_STEP_TIME
    """Time of the command step [s], in (0, duration)."""
    out: Path = REPO_ROOT / "out" / "eval"
    """Output directory (on the command line, default: a new out/eval/<YYYY-mm-dd_HH-MM-SS>/)."""
    transient_fraction: float = 0.3
    """Leading fraction of the duration left out of the steady-state metrics."""
    allow_out_of_range: bool = False
    """Run commands outside the policy's training range (with a warning) instead of refusing."""
    figures: bool = True
    """Write the figures too; --no-figures writes metrics.json and trajectory.npz only."""
    progress: bool = True
    """A progress bar on stderr; --no-progress shows none."""
    overwrite: bool = False
    """Write into a non-empty ``out`` (replacing files of the same name); without it such a folder is refused."""
    record: Path | None = None
    """Also write a video (.mp4 or .gif) of env ``record_env`` of the rollout (hopnewton/eval/render.py)."""
    record_fps: float = 30.0
    """Video frame rate (30: real time)."""
    record_env: int = 0
    """Which env the video shows."""
    record_size: Suppress[tuple[int, int]] = (640, 360)
    """Video width and height [pixels]."""


def check_args(args: EvalArgs) -> None:
    """Range checks that need no policy; raises EvalError."""
    if args.num_envs <= 0 or args.trials <= 0:
        raise EvalError("--num-envs and --trials must be positive")
    if not (math.isfinite(args.duration_s) and args.duration_s > 0):
        raise EvalError(f"--duration must be positive, got {args.duration_s}")
    if not 0 <= args.seed < 2**31:
        raise EvalError(f"--seed must be in [0, 2^31), got {args.seed}")
    if not 0.0 <= args.transient_fraction < 1.0:
        raise EvalError(f"--transient-fraction must be in [0, 1), got {args.transient_fraction}")
    if args.mass_scale is not None and not (math.isfinite(args.mass_scale) and args.mass_scale > 0):
        raise EvalError(f"--mass-scale must be positive, got {args.mass_scale}")
    if args.restitution is not None and not 0.0 <= args.restitution < 1.0:
        raise EvalError(f"--restitution must be in [0, 1), got {args.restitution}")
    if args.contact_dampratio is not None and not (
        math.isfinite(args.contact_dampratio) and args.contact_dampratio > 0
    ):
        raise EvalError(f"--contact-dampratio must be positive, got {args.contact_dampratio}")
    for name, v in (("--vx", args.vx), ("--z", args.z)):
        if v is not None and not math.isfinite(v):
            raise EvalError(f"{name} must be a finite number, got {v}")
    if args.sweep and not args.sweep_speeds:
        raise EvalError("--sweep-speeds needs at least one speed")
    modes = {"--sweep": args.sweep, "--grid": args.grid, "--step": args.step is not None, "--compare": args.compare}
    modes = [name for name, on in modes.items() if on]
    if len(modes) > 1:
        raise EvalError(f"{' and '.join(modes)} cannot be combined: pick one")
    if args.grid:
        if args.vx is not None or args.z is not None:
            raise EvalError("--vx and --z do not apply to --grid; set the cells with --grid-speeds and --grid-heights")
        for name, values in (("--grid-speeds", args.grid_speeds), ("--grid-heights", args.grid_heights)):
            if not values:
                raise EvalError(f"{name} needs at least one value")
            if not all(math.isfinite(v) for v in values):
                raise EvalError(f"{name} must be finite numbers, got {' '.join(f'{v:g}' for v in values)}")
            if len(set(values)) != len(values):
                raise EvalError(f"{name} has a value twice: {' '.join(f'{v:g}' for v in values)}")
    if args.step is not None:
        if args.vx is not None:
            raise EvalError("--vx does not apply to --step; its commands are V0 and V1")
        if len(args.step) != 2 or not all(math.isfinite(v) for v in args.step):
            raise EvalError(f"--step needs two finite speeds V0 V1, got {' '.join(f'{v:g}' for v in args.step)}")
        if not (math.isfinite(args.step_time_s) and 0.0 < args.step_time_s < args.duration_s):
            raise EvalError(f"--step-time must be in (0, --duration {args.duration_s:g}), got {args.step_time_s:g}")
    if args.record is not None:
        from hopnewton.eval.render import RenderError, check_video_path
        from hopnewton.physics.sim import SimConfig
        from hopnewton.util.outputs import OutputError

        if args.compare:
            raise EvalError("--record does not apply to --compare")
        if not (math.isfinite(args.record_fps) and 0 < args.record_fps <= 1.0 / SimConfig().control_dt_s):
            raise EvalError(f"--record-fps must be in (0, {1.0 / SimConfig().control_dt_s:g}], the control rate")
        if not 0 <= args.record_env < planned_num_envs(args):
            raise EvalError(f"--record-env must be in [0, {planned_num_envs(args)}), got {args.record_env}")
        try:
            check_video_path(args.record, args.overwrite)
        except (RenderError, OutputError) as exc:
            raise EvalError(str(exc)) from None
    check_size(planned_num_envs(args), 0, args.device, label=size_label(args))  # the env alone, before any array


def planned_num_envs(args: EvalArgs) -> int:
    """Envs of the rollout: ``num_envs``, or ``trials`` per speed (--sweep) or per cell (--grid)."""
    if args.sweep:
        return args.trials * len(args.sweep_speeds)
    if args.grid:
        return args.trials * len(args.grid_speeds) * len(args.grid_heights)
    return args.num_envs


def size_label(args: EvalArgs) -> str:
    return "--trials x speeds =" if args.sweep else "--trials x cells =" if args.grid else "--num-envs"


def control_steps(duration_s: float, control_dt_s: float) -> int:
    """Control steps of a ``duration_s`` rollout; EvalError if that is not even one step."""
    num_steps = int(round(duration_s / control_dt_s))
    if num_steps < 1:
        raise EvalError(f"--duration {duration_s:g} s is shorter than one control step ({control_dt_s:g} s)")
    return num_steps


def check_size(
    num_envs: int, num_steps: int, device: str, record_body_q: bool = False, label: str = "--num-envs"
) -> None:
    """EvalError (one line) if the env and the host recording of its ``num_steps`` steps do not fit this machine."""
    from hopnewton.util.limits import ResourceError, check_num_envs

    per_step = RECORD_BYTES_PER_ENV_STEP + (BODY_Q_BYTES_PER_ENV_STEP if record_body_q else 0)
    try:
        record = num_envs * (num_steps + 1) * per_step if num_steps else 0
        check_num_envs(num_envs, device, host_bytes=record, label=label)
    except ResourceError as exc:
        raise EvalError(f"{exc}; the recording of {num_steps} steps included" if num_steps else str(exc)) from None
