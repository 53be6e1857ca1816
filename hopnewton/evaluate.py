"""Evaluation behind ``scripts/evaluate.py``: deterministic rollouts, metrics.json, and the paper's figures.

One evaluation = one batched rollout of ``num_envs`` hoppers with per-env commands (v_x_cmd, z_tgt): one
command, a speed sweep, a command grid, or a command step at T (the last two in :mod:`hopnewton.evaluate_grid`),
no domain randomization unless asked, recorded at the control rate (100 Hz) from the env's device arrays.
The first ``transient_fraction`` (30 %, as the paper does) of the duration is discarded for the
steady-state metrics. Every scalar metric is reported per env and as the mean with a 95 % confidence
interval (Student t over envs); docs/EVALUATION.md defines every key of metrics.json and every figure.

Policies: an rsl-rl checkpoint ``model_*.pt`` (the actor is rebuilt with rsl-rl from the run's
config.json, so the weights are exactly that checkpoint's), an exported TorchScript ``policy.pt`` (with
its metadata.json), a run directory, or the built-in baselines ``zero`` (passive hopper, throttle 0) and
``hover`` (:class:`hopnewton.controllers.HoverController`). All of them map the 18-D observation to
throttle; the env receives ``a = 2 throttle - 1``, the inverse of its action mapping.

Outputs in ``--out DIR``: ``metrics.json``, ``trajectory.npz`` (the recorded arrays, what ``--compare``
and the figures read), the figures as PNG, with ``--grid`` ``grid.md``, and with ``--compare`` ``comparison.md``.
The CLI checks ``--out`` (creatable, writable, empty unless ``--overwrite``), the duration and the size
(:func:`hopnewton.limits.check_num_envs`, with the host recording of every step) before anything runs.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import re
import sys
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field, fields, replace
from pathlib import Path

import numpy as np

from hopnewton import REPO_ROOT, G
from hopnewton import evaluate_grid as grid
from hopnewton.cli import ArgumentParser, first_line
from hopnewton.config import run_env_config
from hopnewton.evaluate_grid import GRID_HEIGHTS, GRID_SPEEDS
from hopnewton.outputs import fresh_dir

DEFAULT_VX = 1.5  # the paper's Fig. 3 / Fig. 4 command
DEFAULT_Z = 0.4
BUILTIN_POLICIES = ("zero", "hover")
SWEEP_SPEEDS = (0.5, 1.0, 1.5, 2.0)
DEFAULT_STEP_TIME = 3.0  # [s] of --step
PHASE_POINTS = 100  # samples per normalized hop cycle

FIGURES = {
    "kinematics": "kinematics.png",
    "vertical_phase": "vertical_phase.png",
    "power": "power.png",
    "efficiency_map": "efficiency_map.png",
    "pitch_phase": "pitch_phase.png",
    "tracking": "tracking.png",  # --sweep only
    "grid": "grid.png",  # --grid only
    "step": "step.png",  # --step only
    "power_comparison": "power_comparison.png",  # --compare only
    "pitch_phase_comparison": "pitch_phase_comparison.png",  # --compare only
}
SCALAR_METRICS: tuple[str, ...] = (
    "mean_power_w",
    "mean_power_flight_w",
    "mean_power_stance_w",
    "stance_fraction",
    "vx_mean",
    "vx_rms_error",
    "z_mean",
    "z_rms_error",
    "apex_height_mean",
    "apex_height_error",
    "apex_height_offset",
    "hop_count",
    "hop_frequency_hz",
    "falls",
    "energy_j",
    "energy_steady_j",
    "distance_m",
    "cost_of_transport",
    "lateral_drift_m",
    "drift_per_5m",
    "heading_change_rad",
)
EVENT_LISTS: tuple[str, ...] = ("touchdown_times", "liftoff_times", "apex_times", "apex_heights", "fall_times")
RECORD_BYTES_PER_ENV_STEP = 400
"""Host bytes one env's control step costs a rollout: ~185 B recorded (:class:`Trajectory`: 8 state and 9 step
arrays of float32, the commands in float64), held twice while ``np.stack`` joins the per-step copies."""
BODY_Q_BYTES_PER_ENV_STEP = 112
"""And with ``body_q`` (2 x 7 float32, twice)."""


class EvalError(RuntimeError):
    """A user error: printed as one line, exit status 2."""


# ------------------------------------------------------------------------------------------- arguments


@dataclass
class EvalArgs:
    """What one ``scripts/evaluate.py`` call does (the CLI flags, one field each)."""

    checkpoint: str | None = None
    """model_*.pt, exported policy.pt, or a run directory."""
    policy: str | None = None
    """Built-in baseline instead of a checkpoint: zero (passive) or hover."""
    task: str | None = None
    """Task whose env config is used; default: the checkpoint's, or hop_forward for the baselines."""
    vx: float | None = None
    """Commanded forward speed [m/s]; default 1.5 (clamped into the policy's training range)."""
    z: float | None = None
    """Target apex height [m]; default 0.4 (clamped into the training range)."""
    num_envs: int = 10
    """Parallel trials (different initial states)."""
    duration_s: float = 10.0
    """Rollout length [s]."""
    seed: int = 0
    device: str = "cpu"
    mass_scale: float | None = None
    """Body mass (and inertia) scale of every env; None keeps 1 (or the randomized values)."""
    restitution: float | None = None
    """Nominal foot-ground restitution e in [0, 1), mapped to a contact damping ratio by restitution_to_dampratio."""
    contact_dampratio: float | None = None
    """MuJoCo contact damping ratio of the foot (1 = plastic impact, lower = bouncier); excludes --restitution."""
    randomize: bool = False
    """Keep the task's domain randomization (mass, contact damping, motor gains)."""
    sweep: bool = False
    """Tracking across speeds: ``trials`` envs per speed in ``sweep_speeds``, one batched run."""
    sweep_speeds: tuple[float, ...] = SWEEP_SPEEDS
    trials: int = 10
    """Envs per speed in a sweep, per cell in a grid."""
    grid: bool = False
    """Command grid: ``trials`` envs per cell (v_x,cmd, z_tgt) of grid_speeds x grid_heights, one batched run."""
    grid_speeds: tuple[float, ...] = GRID_SPEEDS
    grid_heights: tuple[float, ...] = GRID_HEIGHTS
    step: tuple[float, float] | None = None
    """(V0, V1): every env is commanded V0 until ``step_time_s``, then V1 [m/s] (z at ``z``)."""
    step_time_s: float = DEFAULT_STEP_TIME
    """Time of the command step [s], in (0, duration)."""
    compare: list[str] = field(default_factory=list)
    """Policies or metrics.json files to compare; the first is the reference."""
    out: Path = REPO_ROOT / "out" / "eval"
    transient_fraction: float = 0.3
    """Leading fraction of the duration left out of the steady-state metrics."""
    allow_out_of_range: bool = False
    """Run commands outside the policy's training range (with a warning) instead of refusing."""
    figures: bool = True
    progress: bool = True
    overwrite: bool = False
    """Write into a non-empty ``out`` (replacing files of the same name); without it such a folder is refused."""
    record: Path | None = None
    """Also write a video (.mp4 or .gif) of env ``record_env`` of the rollout (hopnewton/render.py)."""
    record_fps: float = 30.0
    record_env: int = 0
    record_size: tuple[int, int] = (640, 360)
    """Video width and height [pixels]."""


def parse_args(argv: list[str] | None = None) -> EvalArgs:
    p = ArgumentParser(
        description="Evaluate a hopping policy or baseline: metrics.json and the paper's figures.",
        epilog="Examples: --checkpoint logs/hop_forward/RUN/model_300.pt --vx 1.5 --z 0.4 | --policy hover "
        "| --checkpoint RUN --sweep | --compare RUN_A/model_300.pt RUN_B/model_300.pt hover",
    )
    src = p.add_mutually_exclusive_group()
    src.add_argument("--checkpoint", help="model_*.pt, exported policy.pt, or a run directory")
    src.add_argument("--policy", choices=BUILTIN_POLICIES, help="built-in baseline: zero (passive) or hover")
    src.add_argument("--compare", nargs="+", metavar="X", default=[], help="checkpoints, zero/hover or metrics.json")
    p.add_argument("--task", help="task for the env config (default: the checkpoint's, else hop_forward)")
    p.add_argument("--vx", type=float, help=f"commanded forward speed [m/s] (default {DEFAULT_VX})")
    p.add_argument("--z", type=float, help=f"target apex height [m] (default {DEFAULT_Z})")
    p.add_argument("--num-envs", type=int, default=10, help="parallel trials (default 10)")
    p.add_argument("--duration", type=float, default=10.0, help="rollout length [s] (default 10)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--device", default="cpu", help="Warp/torch device: cpu or cuda:K")
    p.add_argument("--mass-scale", type=float, help="body mass scale of every env (default 1)")
    phys = p.add_mutually_exclusive_group()
    phys.add_argument("--restitution", type=float, help="nominal foot restitution e in [0, 1) (default 0: plastic)")
    phys.add_argument("--contact-dampratio", type=float, help="foot contact damping ratio (default 1)")
    p.add_argument("--randomize", action="store_true", help="keep the task's domain randomization")
    p.add_argument("--sweep", action="store_true", help="tracking across speeds (--trials envs per speed)")
    p.add_argument("--sweep-speeds", type=float, nargs="+", default=list(SWEEP_SPEEDS), metavar="V")
    p.add_argument("--trials", type=int, default=10, help="envs per speed (--sweep) or per cell (--grid) (default 10)")
    p.add_argument("--grid", action="store_true", help="command grid: --trials envs per (v_x,cmd, z_tgt) cell")
    p.add_argument("--grid-speeds", type=float, nargs="+", metavar="V", help=f"grid v_x,cmd (default {GRID_SPEEDS})")
    p.add_argument("--grid-heights", type=float, nargs="+", metavar="Z", help=f"grid z_tgt (default {GRID_HEIGHTS})")
    p.add_argument(
        "--step", type=float, nargs=2, metavar=("V0", "V1"), help="command step V0 -> V1 [m/s] at --step-time"
    )
    p.add_argument("--step-time", type=float, help=f"time of the command step [s] (default {DEFAULT_STEP_TIME})")
    p.add_argument("--transient-fraction", type=float, default=0.3, help="discarded leading fraction (default 0.3)")
    p.add_argument("--allow-out-of-range", action="store_true", help="warn instead of refusing such commands")
    p.add_argument(
        "--out", type=Path, default=None, help="output directory (default: a new out/eval/<YYYY-mm-dd_HH-MM-SS>/)"
    )
    p.add_argument("--overwrite", action="store_true", help="write into --out even if it is not empty")
    p.add_argument("--no-figures", action="store_true", help="write metrics.json and trajectory.npz only")
    p.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    p.add_argument("--record", type=Path, default=None, help="also write a video (.mp4 or .gif) of one env")
    p.add_argument("--record-fps", type=float, default=30.0, help="video frame rate (default 30, real time)")
    p.add_argument("--record-env", type=int, default=0, help="which env the video shows (default 0)")
    a = p.parse_args(argv)
    if a.checkpoint is None and a.policy is None and not a.compare:
        p.error("one of --checkpoint, --policy or --compare is required")
    for flag, value, needs in (
        ("--grid-speeds", a.grid_speeds, a.grid),
        ("--grid-heights", a.grid_heights, a.grid),
        ("--step-time", a.step_time, a.step),
    ):
        if value is not None and not needs:
            raise EvalError(f"{flag} needs {'--grid' if flag.startswith('--grid') else '--step'}")
    return EvalArgs(
        checkpoint=a.checkpoint,
        policy=a.policy,
        task=a.task,
        vx=a.vx,
        z=a.z,
        num_envs=a.num_envs,
        duration_s=a.duration,
        seed=a.seed,
        device=a.device,
        mass_scale=a.mass_scale,
        restitution=a.restitution,
        contact_dampratio=a.contact_dampratio,
        randomize=a.randomize,
        sweep=a.sweep,
        sweep_speeds=tuple(a.sweep_speeds),
        trials=a.trials,
        grid=a.grid,
        grid_speeds=tuple(GRID_SPEEDS if a.grid_speeds is None else a.grid_speeds),
        grid_heights=tuple(GRID_HEIGHTS if a.grid_heights is None else a.grid_heights),
        step=tuple(a.step) if a.step is not None else None,
        step_time_s=DEFAULT_STEP_TIME if a.step_time is None else a.step_time,
        compare=list(a.compare),
        out=a.out if a.out is not None else fresh_dir(REPO_ROOT / "out" / "eval"),
        transient_fraction=a.transient_fraction,
        allow_out_of_range=a.allow_out_of_range,
        figures=not a.no_figures,
        progress=not a.no_progress,
        overwrite=a.overwrite,
        record=a.record,
        record_fps=a.record_fps,
        record_env=a.record_env,
    )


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
        from hopnewton.outputs import OutputError
        from hopnewton.render import RenderError, check_video_path
        from hopnewton.sim import SimConfig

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


def restitution_to_dampratio(e: float) -> float:
    """Contact damping ratio zeta of a linear spring-damper impact whose restitution is ``e``.

    A linear contact of damping ratio zeta < 1 rebounds with e = exp(-zeta pi / sqrt(1 - zeta^2)); the
    inverse is zeta = -ln e / sqrt(pi^2 + ln^2 e), so e = 0 -> zeta = 1 (plastic, the asset's default)
    and e -> 1 -> zeta -> 0. MuJoCo's soft contact is this spring-damper (solref = (timeconst,
    dampratio)), but it is unilateral and the foot is coupled to the body through the leg spring, so
    ``e`` is the nominal restitution of the contact, not a measured bounce of the whole robot.
    """
    if not 0.0 <= e < 1.0:
        raise ValueError(f"restitution must be in [0, 1), got {e}")
    if e == 0.0:
        return 1.0
    ln_e = math.log(e)
    return -ln_e / math.sqrt(math.pi**2 + ln_e**2)


def dampratio_to_restitution(zeta: float) -> float:
    """Inverse of :func:`restitution_to_dampratio` (0 for zeta >= 1)."""
    if zeta >= 1.0:
        return 0.0
    return math.exp(-zeta * math.pi / math.sqrt(1.0 - zeta**2))


# ---------------------------------------------------------------------------------------------- policies


@dataclass
class PolicySource:
    """A resolved policy, before the env exists: what to load and which task and ranges it belongs to."""

    kind: str  # "zero" | "hover" | "checkpoint" | "torchscript"
    label: str
    task: str
    path: Path | None = None
    vx_range: tuple[float, float] | None = None
    z_range: tuple[float, float] | None = None
    run_config: dict | None = None  # config.json of the training run


def _task_ranges(task: str) -> tuple[tuple[float, float], tuple[float, float]]:
    import tasks

    try:
        cfg, _ = tasks.load(task)
    except tasks.UnknownTaskError as exc:
        raise EvalError(str(exc)) from None
    return tuple(cfg.vx_cmd_range), tuple(cfg.z_tgt_range)


def _run_config(directory: Path) -> dict | None:
    path = directory / "config.json"
    if not path.is_file():
        return None
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise EvalError(f"cannot read {path}: {first_line(exc)}") from None


def _check_task(task: str | None, wanted: str | None, what: Path) -> str:
    import tasks

    if task is None and wanted is None:
        raise EvalError(f"cannot tell the task of {what} (no config.json or metadata); pass --task")
    if task is not None and wanted is not None and task != wanted:
        raise EvalError(f"{what} was trained on task '{task}', not '{wanted}'")
    task = task or wanted
    if task not in tasks.TASKS:
        raise EvalError(f"{what}: unknown task '{task}'; available tasks: {', '.join(tasks.TASKS)}")
    return task


def _run_name(run_dir: Path) -> str:
    """A run directory's name without train.py's timestamp prefix (``2026-01-02_03-04-05_name`` -> ``name``)."""
    return re.sub(r"^\d{4}-\d\d-\d\d_\d\d-\d\d-\d\d_", "", run_dir.name) or run_dir.name


def resolve_policy(spec: str, task: str | None = None) -> PolicySource:
    """``zero`` / ``hover`` / a checkpoint, exported policy or run directory -> :class:`PolicySource`.

    Raises EvalError with one line for a missing file, an unreadable one, a wrong observation size or a
    task mismatch.
    """
    import torch

    from hopnewton.observations import OBS_DIM

    if spec in BUILTIN_POLICIES:
        task = _check_task(None, task or "hop_forward", Path(spec))
        return PolicySource(spec, spec, task, None, None, None)
    path = Path(spec)
    if path.is_dir():
        exported = path / "exported" / "policy.pt"
        models = sorted(path.glob("model_*.pt"), key=lambda p: int(re.sub(r"\D", "", p.stem) or 0))
        if models:
            path = models[-1]
        elif exported.is_file():
            path = exported
        else:
            raise EvalError(f"no model_*.pt or exported/policy.pt in {spec}")
    if not path.is_file():
        raise EvalError(f"checkpoint not found: {path}")
    if path.suffix.lower() == ".onnx":
        return _onnx_source(path, task)

    try:  # an exported TorchScript policy
        extra = {"metadata.json": ""}
        with warnings.catch_warnings():  # torch 2.13 deprecates torch.jit.load; train.py still exports TorchScript
            warnings.simplefilter("ignore", DeprecationWarning)
            torch.jit.load(str(path), map_location="cpu", _extra_files=extra)
        meta = json.loads(extra["metadata.json"]) if extra["metadata.json"] else None
        if meta is None and (path.parent / "metadata.json").is_file():
            meta = json.loads((path.parent / "metadata.json").read_text())
        meta = meta or {}
        obs_dim = meta.get("obs_dim")
        if obs_dim is not None and int(obs_dim) != OBS_DIM:
            raise EvalError(f"{path} expects {obs_dim} observations, this env gives {OBS_DIM}")
        run_cfg = _run_config(path.parent.parent)
        meta_task = meta.get("task") or (run_cfg or {}).get("task")
        task = _check_task(meta_task, task, path)
        vx_range, z_range = _task_ranges(task)
        if "vx_cmd_range" in meta:
            vx_range, z_range = tuple(meta["vx_cmd_range"]), tuple(meta["z_tgt_range"])
        label = f"{task}:{_run_name(path.parent.parent)}/exported" if run_cfg else f"{task}:{path.stem}"
        return PolicySource("torchscript", label, task, path, vx_range, z_range, run_cfg)
    except EvalError:
        raise
    except Exception:  # not TorchScript: try an rsl-rl checkpoint
        pass

    from hopnewton.train import TrainError, check_checkpoint

    try:
        ckpt = check_checkpoint(str(path))
    except TrainError as exc:
        raise EvalError(f"{exc} (and not an exported TorchScript policy either)") from None
    sd = ckpt["actor_state_dict"]
    first = sd.get("mlp.0.weight")
    obs_dim = int(first.shape[1]) if first is not None else None
    if "obs_normalizer._mean" in sd:
        obs_dim = int(sd["obs_normalizer._mean"].shape[-1])
    if obs_dim is not None and obs_dim != OBS_DIM:
        raise EvalError(f"{path} expects {obs_dim} observations, this env gives {OBS_DIM}")
    run_cfg = _run_config(path.parent)
    task = _check_task((run_cfg or {}).get("task"), task, path)
    vx_range, z_range = _task_ranges(task)
    if run_cfg and "env" in run_cfg:
        vx_range = tuple(run_cfg["env"].get("vx_cmd_range", vx_range))
        z_range = tuple(run_cfg["env"].get("z_tgt_range", z_range))
    label = f"{task}:{_run_name(path.parent)}/{path.stem}"
    return PolicySource("checkpoint", label, task, path, vx_range, z_range, run_cfg)


def _onnx_source(path: Path, task: str | None) -> PolicySource:
    """An exported ONNX policy (``exported/policy.onnx``); its task and ranges come from the metadata.json beside it."""
    from hopnewton.observations import OBS_DIM

    try:
        import onnx

        model = onnx.load(str(path))
    except Exception as exc:
        raise EvalError(f"{path} is not a readable ONNX model: {first_line(exc)}") from None
    dims = model.graph.input[0].type.tensor_type.shape.dim if model.graph.input else []
    if len(dims) != 2 or dims[1].dim_value != OBS_DIM:
        raise EvalError(f"{path} does not take (N, {OBS_DIM}) observations")
    meta_path = path.parent / "metadata.json"
    meta = json.loads(meta_path.read_text()) if meta_path.is_file() else {}
    run_cfg = _run_config(path.parent.parent)
    task = _check_task(meta.get("task") or (run_cfg or {}).get("task"), task, path)
    vx_range, z_range = _task_ranges(task)
    if "vx_cmd_range" in meta:
        vx_range, z_range = tuple(meta["vx_cmd_range"]), tuple(meta["z_tgt_range"])
    label = f"{task}:{_run_name(path.parent.parent)}/onnx" if run_cfg else f"{task}:{path.stem}"
    return PolicySource("onnx", label, task, path, vx_range, z_range, run_cfg)


@dataclass
class Policy:
    """``act(obs (N, 18)) -> throttle (N, 4)``; ``reset(done (N,) bool)`` after envs restarted."""

    source: PolicySource
    act: Callable
    reset: Callable = lambda done: None


def make_policy(source: PolicySource, env) -> Policy:
    """Instantiate ``source`` for ``env`` (the hover controller and rebuilt actors need the env)."""
    import torch

    from hopnewton.controllers import HoverController, ZeroController
    from hopnewton.policy import ThrottlePolicy

    if source.kind == "zero":
        ctl = ZeroController(env.num_envs, env.device)
        return Policy(source, ctl, ctl.reset)
    if source.kind == "hover":
        ctl = HoverController.for_env(env)
        return Policy(source, ctl, ctl.reset)
    if source.kind == "onnx":
        try:
            import onnxruntime
        except ImportError:
            raise EvalError(
                f"{source.path}: running an ONNX policy needs onnxruntime (pip install onnxruntime)"
            ) from None
        session = onnxruntime.InferenceSession(str(source.path), providers=["CPUExecutionProvider"])
        name = session.get_inputs()[0].name

        def act_onnx(obs):
            out = session.run(None, {name: obs.detach().cpu().numpy().astype(np.float32)})[0]
            return torch.as_tensor(out, device=obs.device)

        return Policy(source, act_onnx)
    if source.kind == "torchscript":
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)
            module = torch.jit.load(str(source.path), map_location=env.device).eval()
    else:
        from rsl_rl.runners import OnPolicyRunner

        import tasks

        ppo_cfg = (source.run_config or {}).get("ppo") or tasks.load(source.task)[1]
        try:
            with contextlib.redirect_stdout(io.StringIO()):  # the runner prints its model summary
                runner = OnPolicyRunner(env, ppo_cfg, None, device=env.device)
                runner.load(str(source.path), map_location=env.device)
        except Exception as exc:
            raise EvalError(f"cannot rebuild the actor of {source.path}: {first_line(exc)}") from None
        module = ThrottlePolicy(runner.alg.get_policy().as_jit()).to(env.device).eval()

    @torch.no_grad()
    def act(obs):
        return module(obs)

    return Policy(source, act)


# --------------------------------------------------------------------------------------------------- env


def build_env_config(
    source: PolicySource,
    args: EvalArgs,
    num_envs: int,
    vx_range: tuple[float, float],
    z: float | tuple[float, float],
):
    """The task's EnvConfig (with the training run's physics from config.json) set up for evaluation.

    ``vx_range`` and ``z`` (one height, or a (low, high) range) must hold every env's command: the env
    samples its commands from them at a reset before :func:`rollout` pins them again.
    """
    z_range = (float(z), float(z)) if np.isscalar(z) else (float(z[0]), float(z[1]))
    run_env = (source.run_config or {}).get("env")
    try:
        env_cfg = run_env_config(source.task, run_env)
    except (TypeError, ValueError) as exc:
        raise EvalError(f"config.json of {source.path} does not fit task {source.task}: {first_line(exc)}") from None
    dt = env_cfg.sim.control_dt_s
    try:
        env_cfg = replace(
            env_cfg,
            num_envs=num_envs,
            device=args.device,
            seed=args.seed,
            vx_cmd_range=tuple(vx_range),
            z_tgt_range=z_range,
            command_resample_s=0.0,
            episode_length_s=args.duration_s + 100 * dt,  # no timeouts inside the rollout
            init_vx_fraction=(0.0, 0.0),  # start without forward speed: the tracking transient is part of the test
            randomization=replace(env_cfg.randomization, enabled=args.randomize),
            curriculum=replace(env_cfg.curriculum, enabled=False),  # the rollout pins every command itself
        )
    except ValueError as exc:
        raise EvalError(str(exc)) from None
    return env_cfg


def make_env(env_cfg, args: EvalArgs):
    import torch

    from hopnewton.env import HopEnv

    try:
        env = HopEnv(env_cfg)
    except ValueError as exc:
        raise EvalError(first_line(exc)) from None
    env.episode_length_buf = torch.zeros(env.num_envs, dtype=torch.int32)  # every env starts its episode now
    mass = env.mass_scale.numpy().copy()
    damp = env.dampratio.numpy().copy()
    if args.mass_scale is not None:
        mass[:] = args.mass_scale
    if args.restitution is not None:
        damp[:] = restitution_to_dampratio(args.restitution)
    if args.contact_dampratio is not None:
        damp[:] = args.contact_dampratio
    if args.mass_scale is not None or args.restitution is not None or args.contact_dampratio is not None:
        env.set_physical_parameters(mass, damp)
    return env


# ----------------------------------------------------------------------------------------------- rollout


@dataclass
class Trajectory:
    """Host copies of one rollout, at the control rate.

    State arrays have K + 1 rows, at t = k dt (row 0 = the initial state): pos_w, lin_vel_w, ang_vel_w,
    ang_vel_b (K+1, N, 3), quat_w (K+1, N, 4, x y z w), leg_q, foot_height (K+1, N) [m], contact (K+1, N),
    v_x_cmd, z_tgt (K+1, N), body_q (K+1, N, 2, 7: body, foot) if recorded. A row right after a failure
    termination is already the reset state. Step arrays have K rows, step k from t_k to t_{k+1}:
    throttle, thrust_n, p_elec_w, p_mech_w (control-step means), omega_rad_s (at the step's end)
    (K, N, 4); touchdown, liftoff, done, terminated (K, N).
    """

    dt: float
    pos_w: np.ndarray
    quat_w: np.ndarray
    lin_vel_w: np.ndarray
    ang_vel_w: np.ndarray
    ang_vel_b: np.ndarray
    leg_q: np.ndarray
    foot_height: np.ndarray
    contact: np.ndarray
    v_x_cmd: np.ndarray
    z_tgt: np.ndarray
    throttle: np.ndarray
    thrust_n: np.ndarray
    p_elec_w: np.ndarray
    p_mech_w: np.ndarray
    omega_rad_s: np.ndarray
    touchdown: np.ndarray
    liftoff: np.ndarray
    done: np.ndarray
    terminated: np.ndarray
    mass_kg: np.ndarray  # (N,) total mass of each env's robot
    mass_scale: np.ndarray
    contact_dampratio: np.ndarray
    body_q: np.ndarray | None = None

    @property
    def num_steps(self) -> int:
        return self.throttle.shape[0]

    @property
    def num_envs(self) -> int:
        return self.throttle.shape[1]

    @property
    def t(self) -> np.ndarray:
        """(K + 1,) state times [s]."""
        return np.arange(self.num_steps + 1) * self.dt

    def save(self, path: Path) -> None:
        arrays = {f.name: getattr(self, f.name) for f in fields(self) if getattr(self, f.name) is not None}
        arrays["dt"] = np.asarray(self.dt)
        np.savez_compressed(path, **arrays)

    @classmethod
    def load(cls, path: Path) -> Trajectory:
        with np.load(path) as data:
            kwargs = {k: data[k] for k in data.files}
        kwargs["dt"] = float(kwargs["dt"])
        return cls(**kwargs)


class ProgressBar:
    """``[#####.....]  45%  450/1000 steps  3.1 s, ETA 3.8 s`` on stderr, redrawn at most 5 times a second."""

    def __init__(self, total: int, label: str = "", enabled: bool = True, width: int = 30):
        self.total, self.label, self.enabled, self.width = total, label, enabled, width
        self.t0 = time.time()
        self._last = 0.0

    def update(self, done: int) -> None:
        if not self.enabled:
            return
        now = time.time()
        if done < self.total and now - self._last < 0.2:
            return
        self._last = now
        frac = done / max(self.total, 1)
        elapsed = now - self.t0
        eta = elapsed / frac * (1 - frac) if frac > 0 else float("nan")
        bar = "#" * int(round(frac * self.width))
        sys.stderr.write(
            f"\r{self.label}[{bar:<{self.width}}] {100 * frac:3.0f}% {done}/{self.total} steps "
            f"{elapsed:.1f} s, ETA {eta:.1f} s "
        )
        if done >= self.total:
            sys.stderr.write("\n")
        sys.stderr.flush()


class PinnedCommands:
    """Per-env commands (v_x_cmd, z_tgt) held fixed against the env's own sampling: written into the env's command
    arrays by :meth:`pin` (call it after a reset or a change of ``vx`` / ``z``; the env resamples at a reset) and
    into the command columns of the observation the policy sees (:meth:`policy_obs`)."""

    def __init__(self, env, v_x_cmd, z_tgt):
        import torch

        from hopnewton.observations import OBS_LAYOUT

        self.env = env
        self.cols = {f.name: f.columns.start for f in OBS_LAYOUT}
        n = env.num_envs
        self.vx = np.broadcast_to(np.asarray(v_x_cmd, np.float32), (n,)).copy()
        self.z = np.broadcast_to(np.asarray(z_tgt, np.float32), (n,)).copy()
        self._vx_t = torch.zeros(n, device=env.device)
        self._z_t = torch.zeros(n, device=env.device)
        self.pin()

    def pin(self) -> None:
        import torch

        self.env.v_x_cmd.assign(self.vx)
        self.env.z_tgt.assign(self.z)
        self._vx_t.copy_(torch.as_tensor(self.vx, device=self.env.device))
        self._z_t.copy_(torch.as_tensor(self.z, device=self.env.device))

    def policy_obs(self, obs):
        obs = obs["policy"]
        obs[:, self.cols["v_x_cmd"]] = self._vx_t
        obs[:, self.cols["z_tgt"]] = self._z_t
        return obs


def rollout(
    env,
    policy: Policy,
    num_steps: int,
    v_x_cmd: np.ndarray,
    z_tgt: np.ndarray,
    record_body_q: bool = False,
    progress: ProgressBar | None = None,
) -> Trajectory:
    """Run ``num_steps`` control steps with each env's command pinned to ``v_x_cmd[i]``, ``z_tgt[i]``.

    ``v_x_cmd`` is per env (N,) (or a scalar), or a schedule (num_steps, N): row k is the command of step k
    (from t_k), what the policy sees at t_k. ``z_tgt`` is per env (N,). The commands are written into the
    env's command arrays at the start, when the schedule changes and after every reset (the env would
    resample them from its ranges), and into the observation's command columns the policy sees.
    """
    import warp as wp

    n = env.num_envs
    v_x_cmd = np.asarray(v_x_cmd, np.float32)
    if v_x_cmd.ndim == 2:
        if v_x_cmd.shape[0] != num_steps:
            raise ValueError(f"a v_x_cmd schedule needs {num_steps} rows, got {v_x_cmd.shape[0]}")
        schedule = np.broadcast_to(v_x_cmd, (num_steps, n)).copy()
    else:
        schedule = np.broadcast_to(v_x_cmd, (max(num_steps, 1), n)).copy()
    commands = PinnedCommands(env, schedule[0], z_tgt)
    vx, zt = commands.vx, commands.z

    s = env.sim
    state_arrays = {
        "pos_w": s.pos_w,
        "quat_w": s.quat_w,
        "lin_vel_w": s.lin_vel_w,
        "ang_vel_w": s.ang_vel_w,
        "ang_vel_b": s.ang_vel_b,
        "leg_q": s.leg_q,
        "foot_height": s.foot_height,
        "contact": s.contact,
    }
    step_arrays = {
        "throttle": env.throttle,
        "thrust_n": env.thrust_mean,
        "p_elec_w": env.p_elec_mean,
        "p_mech_w": env.p_mech_mean,
        "omega_rad_s": env.omega,
        "touchdown": s.touchdown,
        "liftoff": s.liftoff,
        "terminated": env.terminated,
    }
    states = {k: [] for k in state_arrays}
    steps = {k: [] for k in step_arrays}
    steps["done"] = []
    body_q = []

    def record_state():
        for k, a in state_arrays.items():
            states[k].append(np.array(a.numpy()))
        if record_body_q:
            body_q.append(np.array(s.state.body_q.numpy()).reshape(n, 2, 7))

    obs = commands.policy_obs(env.get_observations())
    record_state()
    for k in range(num_steps):
        throttle = policy.act(obs)
        obs_td, _, dones, _ = env.step(2.0 * throttle - 1.0)
        for name, a in step_arrays.items():
            steps[name].append(np.array(a.numpy()))
        done = dones.bool()
        steps["done"].append(done.cpu().numpy())
        record_state()
        changed = k + 1 < num_steps and not np.array_equal(schedule[k + 1], vx)
        if changed:
            vx[:] = schedule[k + 1]
        any_done = bool(done.any())
        if any_done:
            policy.reset(done)
        if changed or any_done:
            commands.pin()
        obs = commands.policy_obs(obs_td)
        if progress is not None:
            progress.update(k + 1)
    wp.synchronize_device(env.wp_device)

    asset = env.sim.asset
    mass_scale = env.mass_scale.numpy().astype(np.float64)
    return Trajectory(
        dt=float(env.control_dt),
        **{k: np.stack(v) for k, v in states.items()},
        v_x_cmd=np.concatenate([schedule[:num_steps], schedule[-1:]]).astype(np.float64),
        z_tgt=np.tile(zt.astype(np.float64), (num_steps + 1, 1)),
        **{k: np.stack(v) for k, v in steps.items()},
        mass_kg=asset.body_mass_kg * mass_scale + asset.foot_mass_kg,
        mass_scale=mass_scale,
        contact_dampratio=env.dampratio.numpy().astype(np.float64),
        body_q=np.stack(body_q) if record_body_q else None,
    )


# ----------------------------------------------------------------------------------------------- metrics


def euler_zyx(quat_xyzw: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Roll, pitch, yaw [rad] of the intrinsic Z-Y-X sequence (the paper's theta_x, theta_y, theta_z)."""
    x, y, z, w = np.moveaxis(np.asarray(quat_xyzw, np.float64), -1, 0)
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def pitch_and_rate(traj: Trajectory) -> tuple[np.ndarray, np.ndarray]:
    """theta_y and d(theta_y)/dt = cos(roll) omega_b,y - sin(roll) omega_b,z, (K+1, N) [rad, rad/s]."""
    roll, pitch, _ = euler_zyx(traj.quat_w)
    w_b = traj.ang_vel_b
    return pitch, np.cos(roll) * w_b[..., 1] - np.sin(roll) * w_b[..., 2]


def stance_steps(traj: Trajectory) -> np.ndarray:
    """(K, N) bool: the foot touched the ground during step k (contact at its end, or a contact event in it)."""
    return (traj.contact[1:] != 0) | (traj.touchdown != 0) | (traj.liftoff != 0)


def find_apexes(traj: Trajectory, env: int) -> tuple[list[float], list[float]]:
    """(times, heights) of the apexes of env ``env``: the highest COM sample of each flight phase.

    A flight phase runs from a liftoff to the next touchdown with no reset in between; its maximum counts
    as an apex when it lies above both ends (a real top of a ballistic arc, so hovering gives none).
    """
    z = traj.pos_w[:, env, 2]
    t = traj.t
    lo = np.flatnonzero(traj.liftoff[:, env]) + 1  # state index at the end of the event's step
    td = np.flatnonzero(traj.touchdown[:, env]) + 1
    resets = np.flatnonzero(traj.done[:, env]) + 1
    times, heights = [], []
    for start in lo:
        nxt = td[td > start]
        if not len(nxt):
            break
        end = nxt[0]
        if np.any((resets > start) & (resets <= end)):
            continue
        k = start + int(np.argmax(z[start : end + 1]))
        if start < k < end and z[k] > z[start] and z[k] > z[end]:
            times.append(float(t[k]))
            heights.append(float(z[k]))
    return times, heights


def _finite_or_none(x: float) -> float | None:
    return float(x) if x is not None and np.isfinite(x) else None


def drift_metrics(traj: Trajectory, env: int, t0: float) -> dict:
    """Lateral drift and heading change of env ``env`` over the steady window (state rows from t0 to the end).

    ``lateral_drift_m`` = abs(y_end - y_0) [m]; ``drift_per_5m`` = lateral_drift_m / abs(x_end - x_0) x 5 (None
    below 0.5 m of travel); ``heading_change_rad`` = max over the window of abs(yaw - yaw_0), yaw unwrapped.
    All None if the env reset in the window (its position and heading jump to the new initial state).
    """
    k0 = int(np.searchsorted(traj.t[1:], t0 + 1e-9, side="right"))  # the first steady step (env_metrics' mask)
    none = {"lateral_drift_m": None, "drift_per_5m": None, "heading_change_rad": None}
    if k0 >= traj.num_steps or np.any(traj.done[k0:, env]):
        return none
    pos = traj.pos_w[k0:, env].astype(np.float64)
    if not np.all(np.isfinite(pos)):
        return none
    _, _, yaw = euler_zyx(traj.quat_w[k0:, env])
    drift = float(abs(pos[-1, 1] - pos[0, 1]))
    dx = float(abs(pos[-1, 0] - pos[0, 0]))
    return {
        "lateral_drift_m": drift,
        "drift_per_5m": drift / dx * 5.0 if dx >= 0.5 else None,
        "heading_change_rad": _finite_or_none(np.max(np.abs(np.unwrap(yaw) - yaw[0]))),
    }


def env_metrics(traj: Trajectory, env: int, transient_fraction: float = 0.3) -> dict:
    """Scalar metrics and event lists of one env (docs/EVALUATION.md defines each)."""
    dt, k_steps = traj.dt, traj.num_steps
    duration = k_steps * dt
    t0 = transient_fraction * duration
    t_end = traj.t[1:]
    steady = t_end > t0 + 1e-9
    window = max(duration - t0, dt)
    p = traj.p_elec_w[:, env].sum(-1).astype(np.float64)
    stance = stance_steps(traj)[:, env]
    vx = traj.lin_vel_w[1:, env, 0].astype(np.float64)
    z = traj.pos_w[1:, env, 2].astype(np.float64)
    vx_cmd = traj.v_x_cmd[1:, env]
    z_tgt = float(traj.z_tgt[0, env])

    def mean(x, mask):
        return float(np.mean(x[mask])) if np.any(mask) else None

    apex_t, apex_h = find_apexes(traj, env)
    apex_t, apex_h = np.asarray(apex_t), np.asarray(apex_h)
    steady_apex = apex_h[apex_t > t0] if len(apex_h) else apex_h
    td_times = t_end[traj.touchdown[:, env] != 0]
    lo_times = t_end[traj.liftoff[:, env] != 0]
    fall_times = t_end[traj.terminated[:, env] != 0]
    distance = float(np.sum(vx[steady]) * dt)
    energy_steady = float(np.sum(p[steady]) * dt)
    cot = energy_steady / (traj.mass_kg[env] * G * distance) if distance > 0.05 else None
    hops = int(np.sum(td_times > t0))
    return {
        "mean_power_w": mean(p, steady),
        "mean_power_flight_w": mean(p, steady & ~stance),
        "mean_power_stance_w": mean(p, steady & stance),
        "stance_fraction": float(np.mean(stance[steady])) if np.any(steady) else None,
        "vx_mean": mean(vx, steady),
        "vx_rms_error": float(np.sqrt(np.mean((vx - vx_cmd)[steady] ** 2))) if np.any(steady) else None,
        "z_mean": mean(z, steady),
        "z_rms_error": float(np.sqrt(np.mean((z[steady] - z_tgt) ** 2))) if np.any(steady) else None,
        "apex_height_mean": float(np.mean(steady_apex)) if len(steady_apex) else None,
        "apex_height_error": float(np.mean(np.abs(steady_apex - z_tgt))) if len(steady_apex) else None,
        "apex_height_offset": float(np.mean(steady_apex - z_tgt)) if len(steady_apex) else None,
        "hop_count": hops,
        "hop_frequency_hz": hops / window,
        "falls": int(len(fall_times)),
        "energy_j": float(np.sum(p) * dt),
        "energy_steady_j": energy_steady,
        "distance_m": distance,
        "cost_of_transport": _finite_or_none(cot),
        **drift_metrics(traj, env, t0),
        "touchdown_times": td_times.round(4).tolist(),
        "liftoff_times": lo_times.round(4).tolist(),
        "apex_times": apex_t.round(4).tolist(),
        "apex_heights": apex_h.round(5).tolist(),
        "fall_times": fall_times.round(4).tolist(),
    }


# Two-sided 95 % Student t quantiles t_{0.975, df}, df = 1..30 (no SciPy dependency); 1.96 beyond.
_T975 = (
    (12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228)
    + (2.201, 2.179, 2.160, 2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086)
    + (2.080, 2.074, 2.069, 2.064, 2.060, 2.056, 2.052, 2.048, 2.045, 2.042)
)


def t975(df: int) -> float:
    return _T975[df - 1] if 1 <= df <= len(_T975) else 1.96


def summarize(values: list) -> dict:
    """{"mean", "ci95": [lo, hi], "std", "n", "per_env"} over the envs whose value is defined."""
    x = np.array([v for v in values if v is not None and np.isfinite(v)], np.float64)
    out = {"mean": None, "ci95": [None, None], "std": None, "n": int(len(x)), "per_env": list(values)}
    if len(x):
        m = float(x.mean())
        sd = float(x.std(ddof=1)) if len(x) > 1 else 0.0
        half = t975(len(x) - 1) * sd / math.sqrt(len(x)) if len(x) > 1 else 0.0
        out.update(mean=m, ci95=[m - half, m + half], std=sd)
    return out


def compute_metrics(traj: Trajectory, transient_fraction: float = 0.3, envs: np.ndarray | None = None) -> dict:
    """Every scalar metric summarized over ``envs`` (default all), plus the per-env event lists."""
    envs = np.arange(traj.num_envs) if envs is None else np.asarray(envs)
    per_env = [env_metrics(traj, int(i), transient_fraction) for i in envs]
    out = {k: summarize([m[k] for m in per_env]) for k in SCALAR_METRICS}
    out.update({k: [m[k] for m in per_env] for k in EVENT_LISTS})
    return out


# ----------------------------------------------------------------------------------------------- figures


def efficiency_map(omega: np.ndarray, tau: np.ndarray, cfg=None) -> np.ndarray:
    """eta = P_mech / P_elec of the motor at speed ``omega`` [rad/s] and load torque ``tau`` [N m] (any shapes).

    Eq. (2)-(3) with the load torque free instead of tied to the propeller (tau = K_m omega^2):
    I_a = tau / K_t + I_static + D_v omega, P_elec = I_a^2 R + tau omega + (I_static + D_v omega) omega K_t.
    On the load curve it equals ``motor_power_from_omega(omega)["efficiency"]``.
    """
    from hopnewton.motor import MotorConfig

    cfg = cfg or MotorConfig()
    omega, tau = np.broadcast_arrays(np.asarray(omega, np.float64), np.asarray(tau, np.float64))
    loss = cfg.i_static + cfg.d_v * omega
    current = tau / cfg.k_t + loss
    p_mech = tau * omega
    p_elec = current**2 * cfg.r_total + p_mech + loss * omega * cfg.k_t
    return np.divide(p_mech, p_elec, out=np.zeros_like(p_elec), where=p_elec > 0)


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _break_at_resets(traj: Trajectory, env: int, *series: np.ndarray) -> list[np.ndarray]:
    """Copies of state series (K + 1,) with a NaN before every post-reset row, so lines do not join a reset."""
    cut = np.flatnonzero(traj.done[:, env]) + 1
    return [np.insert(np.asarray(y, np.float64), cut, np.nan) for y in series]


def _shade_stance(ax, t: np.ndarray, contact: np.ndarray, label: bool = True) -> None:
    ax.fill_between(
        t,
        0,
        1,
        where=contact != 0,
        step="post",
        transform=ax.get_xaxis_transform(),
        color="0.85",
        lw=0,
        label="stance" if label else None,
    )


def _mark_transient(ax, t0: float) -> None:
    ax.axvline(t0, color="0.4", ls=":", lw=1)


def fig_kinematics(traj: Trajectory, env: int, t0: float, path: Path, title: str) -> None:
    plt = _plt()
    t = traj.t
    pitch, _ = pitch_and_rate(traj)
    fig, axes = plt.subplots(3, 1, figsize=(7.5, 6.5), sharex=True)
    rows = (
        (traj.pos_w[:, env, 2], traj.z_tgt[:, env], "z [m]", "z_tgt"),
        (traj.lin_vel_w[:, env, 0], traj.v_x_cmd[:, env], "v_x [m/s]", "v_x,cmd"),
        (np.degrees(pitch[:, env]), None, "pitch θ_y [deg]", None),
    )
    for i, (ax, (y, ref, ylabel, ref_label)) in enumerate(zip(axes, rows, strict=True)):
        _shade_stance(ax, t, traj.contact[:, env], label=i == 0)
        ax.plot(t, y, color="tab:red", lw=1.3)
        if ref is not None:
            ax.plot(t, ref, color="k", ls="--", lw=1, label=ref_label)
        _mark_transient(ax, t0)
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
    apex_t, apex_h = find_apexes(traj, env)
    axes[0].plot(apex_t, apex_h, "v", color="tab:red", ms=4, label="apex")
    for j, tf in enumerate(traj.t[1:][traj.terminated[:, env] != 0]):
        for ax in axes:
            ax.axvline(tf, color="tab:purple", lw=1.2, label="fall (reset)" if j == 0 and ax is axes[0] else None)
    for ax in axes[:2]:
        ax.legend(loc="upper right", fontsize=8)
    axes[-1].set_xlabel("time [s]")
    axes[0].set_title(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def fig_vertical_phase(traj: Trajectory, env: int, t0: float, path: Path, title: str) -> None:
    plt = _plt()
    t = traj.t
    z, vz = traj.pos_w[:, env, 2], traj.lin_vel_w[:, env, 2]
    steady = t >= t0
    fig, ax = plt.subplots(figsize=(6, 5))
    zl, vzl = _break_at_resets(traj, env, z, vz)
    steady_l = _break_at_resets(traj, env, steady.astype(float))[0] > 0.5
    ax.plot(np.where(steady_l, np.nan, zl), vzl, color="0.7", lw=0.8, label=f"transient (t < {t0:.1f} s)")
    sc = ax.scatter(z[steady], vz[steady], c=t[steady], s=3, cmap="Reds", vmin=t0 - 0.3 * (t[-1] - t0))
    ax.plot(np.where(steady_l, zl, np.nan), vzl, color="tab:red", lw=0.6, alpha=0.6)
    td = np.flatnonzero(traj.touchdown[:, env]) + 1
    td = td[t[td] >= t0]
    ax.plot(z[td], vz[td], "kx", ms=5, label="touchdown")
    ax.axvline(traj.z_tgt[0, env], color="k", ls="--", lw=0.8, label="z_tgt")
    fig.colorbar(sc, ax=ax, label="time [s]")
    ax.set_xlabel("z [m]")
    ax.set_ylabel("dz/dt [m/s]")
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def fig_power(traj: Trajectory, env: int, t0: float, mean_power: float | None, path: Path, title: str) -> None:
    plt = _plt()
    t_end = traj.t[1:]
    p = traj.p_elec_w[:, env].sum(-1)
    energy = np.cumsum(p) * traj.dt
    fig, ax = plt.subplots(figsize=(7.5, 4))
    _shade_stance(ax, traj.t, traj.contact[:, env])
    ax.plot(t_end, p, color="tab:red", lw=1.0, label="P_elec (4 motors)")
    if mean_power is not None:
        ax.hlines(mean_power, t0, t_end[-1], color="tab:red", ls="--", lw=1.2, label=f"steady mean {mean_power:.2f} W")
    _mark_transient(ax, t0)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("electrical power [W]")
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax2 = ax.twinx()
    ax2.plot(t_end, energy, color="k", lw=1.2, label="cumulative energy")
    ax2.set_ylabel("energy [J]")
    ax2.set_ylim(bottom=0)
    lines = ax.get_legend_handles_labels()
    lines2 = ax2.get_legend_handles_labels()
    ax.legend(lines[0] + lines2[0], lines[1] + lines2[1], fontsize=8, loc="upper left")
    ax.set_title(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def fig_efficiency_map(traj: Trajectory, t0: float, path: Path, title: str, motor=None) -> None:
    """eta(omega, tau) contour, the propeller load curve, and the steady operating points of every rotor.

    Below the map, the distribution of rotor speed over the steady stance and flight steps (the operating
    envelope along the load curve the points lie on).
    """
    from hopnewton.motor import MotorConfig, efficiency_peak, motor_power

    plt = _plt()
    cfg = motor or MotorConfig()
    w = np.linspace(1.0, cfg.omega_max, 300)
    tau_max = 1.35 * cfg.k_m * cfg.omega_max**2
    tau = np.linspace(0.0, tau_max, 300)
    ww, tt = np.meshgrid(w, tau)
    eta = efficiency_map(ww, tt, cfg)
    fig, (ax, hist) = plt.subplots(
        2, 1, figsize=(7.5, 6.5), sharex=True, gridspec_kw={"height_ratios": [4, 1.2]}, layout="constrained"
    )
    cs = ax.contourf(ww, tt * 1e3, eta, levels=np.linspace(0, 0.8, 17), cmap="viridis", extend="max")
    ax.contour(ww, tt * 1e3, eta, levels=[0.5, 0.6, 0.62], colors="w", linewidths=0.5, alpha=0.7)
    fig.colorbar(cs, ax=ax, label="η = P_mech / P_elec", pad=0.01)
    ax.plot(w, cfg.k_m * w**2 * 1e3, color="w", lw=1.0, ls="--", label="propeller load τ = K_m ω²", zorder=2)
    steady = traj.t[1:] > t0
    stance = stance_steps(traj) & steady[:, None]
    flight = traj.omega_rad_s[~stance & steady[:, None]].ravel()
    omega = traj.omega_rad_s[stance]  # (M, 4)
    vcmd = np.repeat(traj.v_x_cmd[1:][stance][:, None], 4, axis=1)
    if flight.size:
        ax.scatter(flight, cfg.k_m * flight**2 * 1e3, s=10, color="0.75", alpha=0.5, edgecolors="none",
                   label="flight operating points", zorder=3)  # fmt: skip
    if omega.size:
        sc = ax.scatter(omega.ravel(), cfg.k_m * omega.ravel() ** 2 * 1e3, c=vcmd.ravel(), cmap="autumn", s=22,
                        edgecolors="k", linewidths=0.3, label="stance operating points", zorder=4, vmin=0.0,
                        vmax=max(2.0, vcmd.max()))  # fmt: skip
        fig.colorbar(sc, ax=hist, label="v_x,cmd [m/s]", pad=0.01)
    peak = efficiency_peak(cfg)
    ax.plot(peak["omega"], cfg.k_m * peak["omega"] ** 2 * 1e3, "w*", ms=13, mec="k", zorder=5,
            label=f"η max {peak['efficiency']:.3f} at {peak['omega']:.0f} rad/s")  # fmt: skip
    hover_w = float(motor_power(traj.mass_kg.mean() * G / 4, cfg)["omega"])
    ax.plot(hover_w, cfg.k_m * hover_w**2 * 1e3, "wo", ms=8, mec="k", zorder=5, label=f"hover {hover_w:.0f} rad/s")
    ax.set_xlim(0, cfg.omega_max)
    ax.set_ylim(0, tau_max * 1e3)
    ax.set_ylabel("load torque τ [mN m]")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7, loc="upper left")
    bins = np.linspace(0, cfg.omega_max, 60)
    if flight.size:
        hist.hist(flight, bins=bins, color="0.6", alpha=0.7, density=True, label="flight")
    if omega.size:
        hist.hist(omega.ravel(), bins=bins, color="tab:orange", alpha=0.8, density=True, histtype="stepfilled",
                  label="stance")  # fmt: skip
    hist.axvline(peak["omega"], color="k", ls=":", lw=1)
    hist.set_yticks([])
    hist.set_ylabel("density")
    hist.set_xlabel("rotor speed ω [rad/s]")
    if flight.size or omega.size:
        hist.legend(fontsize=7, loc="upper left")
    fig.savefig(path, dpi=120)
    plt.close(fig)


def hop_cycles(traj: Trajectory, envs, t0: float, points: int = PHASE_POINTS) -> np.ndarray:
    """(C, points, 2) pitch and pitch rate over each steady hop cycle (touchdown to touchdown), phase-normalized."""
    pitch, rate = pitch_and_rate(traj)
    t = traj.t
    cycles = []
    phase = np.linspace(0.0, 1.0, points, endpoint=False)
    for env in envs:
        td = np.flatnonzero(traj.touchdown[:, env]) + 1
        td = td[t[td] >= t0]
        resets = np.flatnonzero(traj.done[:, env]) + 1
        for a, b in zip(td[:-1], td[1:], strict=True):
            if b - a < 3 or np.any((resets > a) & (resets <= b)):
                continue
            s = (t[a : b + 1] - t[a]) / (t[b] - t[a])
            cycles.append(
                np.stack([np.interp(phase, s, pitch[a : b + 1, env]), np.interp(phase, s, rate[a : b + 1, env])], -1)
            )
    return np.array(cycles).reshape(-1, points, 2)


def _band_mask(mean: np.ndarray, half: np.ndarray, xg: np.ndarray, yg: np.ndarray) -> np.ndarray:
    """Union of the axis-aligned ellipses (mean_j, half_j) over phase points j, rasterized on the grid."""
    mask = np.zeros(xg.shape, bool)
    hx = np.maximum(half[:, 0], 1e-9)
    hy = np.maximum(half[:, 1], 1e-9)
    for (mx, my), ax_, ay_ in zip(mean, hx, hy, strict=True):
        mask |= ((xg - mx) / ax_) ** 2 + ((yg - my) / ay_) ** 2 <= 1.0
    return mask


def draw_pitch_cycles(ax, cycles: np.ndarray, color: str, label: str) -> None:
    """Mean cycle (solid) and the 95 % band of the cycle-to-cycle distribution (mean +- 1.96 std per phase)."""
    if len(cycles) == 0:
        return
    deg = np.degrees(cycles)
    mean = deg.mean(0)
    half = 1.96 * deg.std(0, ddof=1) if len(deg) > 1 else np.zeros_like(mean)
    closed = np.vstack([mean, mean[:1]])
    if len(deg) > 1:
        lo = (mean - half).min(0)
        hi = (mean + half).max(0)
        pad = 0.05 * (hi - lo + 1e-6)
        xs = np.linspace(lo[0] - pad[0], hi[0] + pad[0], 300)
        ys = np.linspace(lo[1] - pad[1], hi[1] + pad[1], 300)
        xg, yg = np.meshgrid(xs, ys)
        mask = _band_mask(mean, half, xg, yg)
        ax.contourf(xg, yg, mask.astype(float), levels=[0.5, 1.5], colors=[color], alpha=0.25)
    ax.plot(closed[:, 0], closed[:, 1], color=color, lw=2, label=f"{label}: mean of {len(deg)} cycles")
    ax.plot(mean[0, 0], mean[0, 1], "o", color=color, ms=5)


def fig_pitch_phase(traj: Trajectory, envs, t0: float, path: Path, title: str) -> int:
    plt = _plt()
    cycles = hop_cycles(traj, envs, t0)
    fig, ax = plt.subplots(figsize=(6, 5))
    if len(cycles) >= 1:
        for c in np.degrees(cycles):
            ax.plot(c[:, 0], c[:, 1], color="tab:red", lw=0.3, alpha=0.25)
        draw_pitch_cycles(ax, cycles, "tab:red", "policy")
        ax.legend(fontsize=8, loc="upper right", title="shaded: 95 % band; dot: touchdown", title_fontsize=7)
    else:
        pitch, rate = pitch_and_rate(traj)
        steady = traj.t >= t0
        ax.plot(np.degrees(pitch[steady, envs[0]]), np.degrees(rate[steady, envs[0]]), color="0.5", lw=0.8)
        ax.text(
            0.5, 0.95, "no complete hop cycles: raw steady trajectory", transform=ax.transAxes, ha="center", fontsize=8
        )
    ax.set_xlabel("pitch θ_y [deg]")
    ax.set_ylabel("dθ_y/dt [deg/s]")
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return len(cycles)


def fig_tracking(traj: Trajectory, speeds, groups: dict, t0: float, path: Path, title: str) -> None:
    """Tracking across commanded speeds: v_x(t) and apexes per speed, steady means with 95 % CIs."""
    plt = _plt()
    t = traj.t
    colors = plt.get_cmap("plasma")(np.linspace(0.05, 0.85, len(speeds)))
    fig, axes = plt.subplots(2, 2, figsize=(11, 7))
    (a_v, a_z), (s_v, s_z) = axes
    any_apex = any(len(find_apexes(traj, int(i))[0]) for v in speeds for i in groups[v]["envs"])
    for v, c in zip(speeds, colors, strict=True):
        envs = groups[v]["envs"]
        for ax, y in ((a_v, traj.lin_vel_w[:, envs, 0]), (a_z, None if any_apex else traj.pos_w[:, envs, 2])):
            if y is None:
                continue
            m = y.mean(1)
            half = t975(len(envs) - 1) * y.std(1, ddof=1) / math.sqrt(len(envs)) if len(envs) > 1 else 0 * m
            ax.plot(t, m, color=c, lw=1.2, label=f"{v:g} m/s")
            ax.fill_between(t, m - half, m + half, color=c, alpha=0.25, lw=0)
        a_v.axhline(v, color=c, ls="--", lw=0.8)
        if any_apex:
            for i in envs:
                at, ah = find_apexes(traj, int(i))
                a_z.plot(at, ah, ".", color=c, ms=3)
    z_tgt = float(traj.z_tgt[0, 0])
    a_z.axhline(z_tgt, color="k", ls="--", lw=1, label="z_tgt")
    for ax in (a_v, a_z):
        _mark_transient(ax, t0)
        ax.set_xlabel("time [s]")
        ax.set_xlim(0, t[-1])
        ax.grid(alpha=0.3)
    a_v.set_ylabel("v_x [m/s] (mean, 95 % CI over trials)")
    a_z.set_ylabel("apex height [m] (every hop)" if any_apex else "z [m] (no apexes: mean, 95 % CI)")
    a_v.legend(fontsize=8, ncol=2)
    a_z.legend(fontsize=8)

    def errbar(ax, key, ref, ylabel):
        for v, c in zip(speeds, colors, strict=True):
            s = groups[v]["metrics"][key]
            if s["mean"] is None:
                continue
            lo, hi = s["ci95"]
            ax.errorbar([v], [s["mean"]], yerr=[[s["mean"] - lo], [hi - s["mean"]]], fmt="o", color=c, capsize=4)
        ax.plot(speeds, ref, "k--", lw=1, label="command")
        ax.set_xlabel("commanded v_x [m/s]")
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)

    errbar(s_v, "vx_mean", list(speeds), "steady v_x [m/s] (mean, 95 % CI)")
    if any_apex:
        errbar(s_z, "apex_height_mean", [z_tgt] * len(speeds), "steady apex height [m] (mean, 95 % CI)")
    else:
        errbar(s_z, "z_mean", [z_tgt] * len(speeds), "steady mean z [m] (no apexes; mean, 95 % CI)")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


# ------------------------------------------------------------------------------------------- evaluation


def _default_command(value: float | None, default: float, rng: tuple[float, float] | None) -> float:
    if value is not None:
        return float(value)
    return float(np.clip(default, *rng)) if rng else default


def check_command(name: str, value: float, rng: tuple[float, float] | None, source: PolicySource, allow: bool) -> None:
    """Refuse (EvalError) or warn about a command outside the policy's training range."""
    if rng is None or rng[0] - 1e-9 <= value <= rng[1] + 1e-9:
        return
    msg = f"{name} {value:g} is outside the range policy {source.label} was trained on, [{rng[0]:g}, {rng[1]:g}]"
    if not allow:
        raise EvalError(f"{msg}; pass --allow-out-of-range to run it anyway")
    print(f"warning: {msg}", file=sys.stderr)


@dataclass
class CommandPlan:
    """The per-env commands of one evaluation, checked against the policy's training ranges."""

    vx_env: np.ndarray
    """(N,) v_x,cmd [m/s] of the steady window (V1 with --step)."""
    z_env: np.ndarray
    """(N,) z_tgt [m]."""
    vx_focus: float | None
    """Command of the single-rollout figures (with --sweep the speed nearest --vx; None with --grid)."""
    z_focus: float | None
    vx_range: tuple[float, float]
    """Every v_x,cmd of the rollout, the step's V0 included (the env's command range)."""


def command_plan(args: EvalArgs, source: PolicySource) -> CommandPlan:
    """The commands of a single run, ``--sweep``, ``--grid`` or ``--step``; EvalError for one out of range."""

    def check(name, values, rng):
        for v in values:
            check_command(name, float(v), rng, source, args.allow_out_of_range)

    if args.grid:
        _, vx_env, z_env = grid.grid_commands(args.grid_speeds, args.grid_heights, args.trials)
        check("grid speed", args.grid_speeds, source.vx_range)
        check("grid height", args.grid_heights, source.z_range)
        return CommandPlan(vx_env, z_env, None, None, (float(vx_env.min()), float(vx_env.max())))
    z = _default_command(args.z, DEFAULT_Z, source.z_range)
    check_command("--z", z, source.z_range, source, args.allow_out_of_range)
    if args.sweep:
        speeds = [float(v) for v in args.sweep_speeds]
        check("sweep speed", speeds, source.vx_range)
        vx_env = np.repeat(speeds, args.trials)
        vx_focus = min(speeds, key=lambda v: abs(v - _default_command(args.vx, DEFAULT_VX, source.vx_range)))
        vx_range = (min(speeds), max(speeds))
    elif args.step is not None:
        v0, v1 = (float(v) for v in args.step)
        check("--step speed", (v0, v1), source.vx_range)
        vx_env, vx_focus, vx_range = np.full(args.num_envs, v1), v1, (min(v0, v1), max(v0, v1))
    else:
        vx = _default_command(args.vx, DEFAULT_VX, source.vx_range)
        check_command("--vx", vx, source.vx_range, source, args.allow_out_of_range)
        vx_env, vx_focus, vx_range = np.full(args.num_envs, vx), vx, (vx, vx)
    return CommandPlan(vx_env, np.full(len(vx_env), z), vx_focus, z, vx_range)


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
    from hopnewton.limits import ResourceError, check_num_envs

    per_step = RECORD_BYTES_PER_ENV_STEP + (BODY_Q_BYTES_PER_ENV_STEP if record_body_q else 0)
    try:
        record = num_envs * (num_steps + 1) * per_step if num_steps else 0
        check_num_envs(num_envs, device, host_bytes=record, label=label)
    except ResourceError as exc:
        raise EvalError(f"{exc}; the recording of {num_steps} steps included" if num_steps else str(exc)) from None


def evaluate(args: EvalArgs, source: PolicySource | None = None, record_body_q: bool = False) -> dict:
    """One evaluation (a single command, ``--sweep``, ``--grid`` or ``--step``) into ``args.out``.

    Returns the metrics dict (what metrics.json holds) plus ``"_trajectory"``, the :class:`Trajectory`.
    """
    import torch

    check_args(args)
    source = source or resolve_policy(args.checkpoint or args.policy, args.task)
    plan = command_plan(args, source)
    torch.manual_seed(args.seed)
    z_range = (float(plan.z_env.min()), float(plan.z_env.max()))
    env_cfg = build_env_config(source, args, len(plan.vx_env), plan.vx_range, z_range)
    num_steps = control_steps(args.duration_s, env_cfg.sim.control_dt_s)
    record_body_q = record_body_q or args.record is not None
    check_size(len(plan.vx_env), num_steps, args.device, record_body_q, size_label(args))
    t_start = time.time()
    env = make_env(env_cfg, args)
    policy = make_policy(source, env)
    vx_cmd = plan.vx_env
    if args.step is not None:
        v0, v1 = args.step
        vx_cmd = grid.step_schedule(num_steps, env.control_dt, len(vx_cmd), v0, v1, args.step_time_s)
    bar = ProgressBar(num_steps, f"{source.label} ", enabled=args.progress)
    t_roll = time.time()
    traj = rollout(env, policy, num_steps, vx_cmd, plan.z_env, record_body_q, bar)
    t_done = time.time()
    metrics = write_outputs(args, source, traj, plan, env_cfg)
    metrics["timing_s"] = {
        "build": round(t_roll - t_start, 2),
        "rollout": round(t_done - t_roll, 2),
        "outputs": round(time.time() - t_done, 2),
    }
    if args.record is not None:
        from hopnewton.render import RenderError, render_video

        t_video = time.time()
        try:
            frames = render_video(
                traj, env_cfg.sim.asset, args.record, args.record_fps, args.record_env, args.record_size
            )
        except RenderError as exc:
            raise EvalError(str(exc)) from None
        metrics["video"] = {"path": str(args.record), "frames": frames, "fps": args.record_fps, "env": args.record_env}
        metrics["timing_s"]["video"] = round(time.time() - t_video, 2)
    (args.out / "metrics.json").write_text(json.dumps(metrics, indent=1))
    metrics["_trajectory"] = traj
    return metrics


def write_outputs(args: EvalArgs, source: PolicySource, traj: Trajectory, plan: CommandPlan, env_cfg) -> dict:
    """metrics.json's content (returned, not written), trajectory.npz, grid.md and the figures, into ``args.out``."""
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    duration = traj.num_steps * traj.dt
    frac = args.transient_fraction
    if args.step is not None:  # the steady window is the response to the step: from the step to the end
        t_step = grid.step_index(traj.dt, args.step_time_s) * traj.dt
        frac = t_step / duration
    t0 = frac * duration
    metrics: dict = {
        "policy": {"label": source.label, "kind": source.kind, "task": source.task, "path": str(source.path or "")},
        "command": {"vx": None if args.sweep else plan.vx_focus, "z": plan.z_focus},
        "settings": {
            "num_envs": traj.num_envs,
            "duration_s": duration,
            "control_dt_s": traj.dt,
            "seed": args.seed,
            "device": args.device,
            "transient_fraction": frac,
            "steady_window_s": [t0, duration],
            "randomize": args.randomize,
            "mass_scale": traj.mass_scale.tolist(),
            "contact_dampratio": traj.contact_dampratio.tolist(),
            "restitution_nominal": [dampratio_to_restitution(d) for d in traj.contact_dampratio],
            "mass_kg": traj.mass_kg.tolist(),
            "v_x_cmd": [float(v) for v in plan.vx_env],
            "z_tgt": [float(z) for z in plan.z_env],
            "init": {
                "z_range_m": list(env_cfg.init_z_range),
                "vz_range_m_s": list(env_cfg.init_vz_range),
                "tilt_rad": env_cfg.init_tilt_rad,
                "yaw_rad": env_cfg.init_yaw_rad,
                "rate_rad_s": env_cfg.init_rate_rad_s,
                "vx_fraction": list(env_cfg.init_vx_fraction),
            },
        },
    }
    metrics.update(compute_metrics(traj, frac))
    figures = []
    if args.sweep:
        groups = {}
        for v in args.sweep_speeds:
            envs = np.flatnonzero(np.isclose(plan.vx_env, v))
            groups[float(v)] = {"envs": envs, "metrics": compute_metrics(traj, frac, envs)}
        metrics["sweep"] = {f"{v:g}": g["metrics"] for v, g in groups.items()}
    if args.grid:
        cells, _, _ = grid.grid_commands(args.grid_speeds, args.grid_heights, args.trials)
        n = args.trials
        cell_metrics = [compute_metrics(traj, frac, np.arange(c * n, (c + 1) * n)) for c in range(len(cells))]
        summary = [grid.cell_summary(v, z, m) for (v, z), m in zip(cells, cell_metrics, strict=True)]
        metrics["grid"] = {
            "speeds": [float(v) for v in args.grid_speeds],
            "heights": [float(z) for z in args.grid_heights],
            "trials": n,
            "cells": [{"vx_cmd": v, "z_tgt": z, "metrics": m} for (v, z), m in zip(cells, cell_metrics, strict=True)],
        }
        metrics["grid_summary"] = {"targets": grid.grid_targets(), "cells": summary}
        metrics["grid_cells_met"] = int(sum(c["ok"] for c in summary))
        header = (
            f"Command grid of {source.label}: {n} envs per cell x {duration:g} s, steady window from {t0:g} s; "
            f"targets: abs(v_x mean - v_x,cmd) <= {grid.VX_TOL:g} m/s ({grid.VX_TOL_FAST:g} at "
            f"{grid.FAST_SPEED:g} m/s), apex error <= {grid.APEX_TOL:g} m, no falls, hop frequency >= "
            f"{grid.MIN_HOP_HZ:g} Hz. Means over the cell's envs.\n\n"
        )
        (out / "grid.md").write_text(header + grid.grid_table(summary))
        if args.figures:
            title = f"Command grid, {n} envs per cell ({source.label}); hatched / red: misses its target or falls"
            grid.fig_grid(summary, args.grid_speeds, args.grid_heights, out / FIGURES["grid"], title)
            figures.append(FIGURES["grid"])
    if args.step is not None:
        v0, v1 = (float(v) for v in args.step)
        settle = grid.step_settle_times(traj.t, traj.lin_vel_w[:, :, 0], traj.done, v1, t_step)
        metrics["step"] = {
            "v0": v0,
            "v1": v1,
            "t_step": t_step,
            "window_s": grid.SETTLE_WINDOW_S,
            "tolerance_m_s": grid.SETTLE_TOL,
            "settle_time_s": summarize(settle),
            "settled": [s is not None for s in settle],
        }
        if args.figures:
            title = (
                f"Command step {v0:g} -> {v1:g} m/s at {t_step:g} s, {traj.num_envs} envs ({source.label}, "
                f"z_tgt {plan.z_focus:g} m)"
            )
            grid.fig_step(traj.t, traj.lin_vel_w[:, :, 0], traj.v_x_cmd[:, 0], t_step, settle, out / FIGURES["step"],
                          title)  # fmt: skip
            figures.append(FIGURES["step"])
    traj.save(out / "trajectory.npz")
    if args.figures and not args.grid:  # a grid's cells share no one command: it draws grid.png only
        vx_focus, z = plan.vx_focus, plan.z_focus
        focus_envs = np.flatnonzero(np.isclose(plan.vx_env, vx_focus))
        rep = int(focus_envs[0])
        focus_metrics = compute_metrics(traj, frac, focus_envs) if args.sweep else metrics
        p_rep = focus_metrics["mean_power_w"]["per_env"][0]
        head = f"{source.label}: v_x,cmd {vx_focus:g} m/s, z_tgt {z:g} m"
        if args.step is not None:
            head = f"{source.label}: v_x,cmd {args.step[0]:g} -> {args.step[1]:g} m/s at {t0:g} s, z_tgt {z:g} m"
        fig_kinematics(traj, rep, t0, out / FIGURES["kinematics"], f"Kinematics, env {rep}\n{head}")
        fig_vertical_phase(
            traj, rep, t0, out / FIGURES["vertical_phase"], f"Vertical phase portrait, env {rep}\n{head}"
        )
        fig_power(traj, rep, t0, p_rep, out / FIGURES["power"], f"Electrical power, env {rep}\n{head}")
        fig_efficiency_map(
            traj,
            t0,
            out / FIGURES["efficiency_map"],
            f"Actuator efficiency map and steady operating points\n{source.label}",
            env_cfg.motor,
        )
        n_cycles = fig_pitch_phase(
            traj, focus_envs, t0, out / FIGURES["pitch_phase"], f"Pitch phase portrait, {len(focus_envs)} envs\n{head}"
        )
        metrics["pitch_cycles"] = n_cycles
        figures += [FIGURES[k] for k in ("kinematics", "vertical_phase", "power", "efficiency_map", "pitch_phase")]
        if args.sweep:
            fig_tracking(
                traj,
                [float(v) for v in args.sweep_speeds],
                groups,
                t0,
                out / FIGURES["tracking"],
                f"Tracking across speeds, {args.trials} trials each ({source.label}, z_tgt {z:g} m)",
            )
            figures.append(FIGURES["tracking"])
    metrics["figures"] = figures
    return metrics


# ---------------------------------------------------------------------------------------------- compare


def _slug(label: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", label).strip("_") or "policy"


def _load_result(path: Path) -> tuple[dict, Trajectory | None]:
    metrics_path = path / "metrics.json" if path.is_dir() else path
    try:
        metrics = json.loads(metrics_path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise EvalError(f"cannot read {metrics_path}: {first_line(exc)}") from None
    if "mean_power_w" not in metrics:
        raise EvalError(f"{metrics_path} is not an evaluation metrics.json (no mean_power_w)")
    npz = metrics_path.parent / "trajectory.npz"
    return metrics, Trajectory.load(npz) if npz.is_file() else None


def _fmt(summary: dict, digits: int) -> str:
    if summary["mean"] is None:
        return "-"
    m = summary["mean"]
    half = (summary["ci95"][1] - summary["ci95"][0]) / 2
    return f"{m:.{digits}f} ± {half:.{digits}f}" if summary["n"] > 1 else f"{m:.{digits}f}"


def comparison_table(results: list[tuple[str, dict]]) -> str:
    """The paper's power comparison as Markdown; reductions are of the first (reference) policy vs each row."""
    ref_label, ref = results[0]
    p_ref = ref["mean_power_w"]["mean"]
    lines = [
        f"| policy | mean power [W] | P_flight [W] | P_stance [W] | reduction by {ref_label} [%] | "
        "v_x RMS error [m/s] | apex error [m] | hop freq [Hz] | CoT | falls | envs x s |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for label, m in results:
        p = m["mean_power_w"]["mean"]
        if label == ref_label and m is ref:
            red = "(reference)"
        elif p is None or p_ref is None or p <= 0:
            red = "-"
        else:
            red = f"{100 * (p - p_ref) / p:.0f}"
        falls = m["falls"]["per_env"]
        lines.append(
            f"| {label} | {_fmt(m['mean_power_w'], 2)} | {_fmt(m['mean_power_flight_w'], 2)} | "
            f"{_fmt(m['mean_power_stance_w'], 2)} | {red} | {_fmt(m['vx_rms_error'], 3)} | "
            f"{_fmt(m['apex_height_error'], 3)} | {_fmt(m['hop_frequency_hz'], 2)} | "
            f"{_fmt(m['cost_of_transport'], 2)} | {int(sum(falls))} | "
            f"{m['settings']['num_envs']} x {m['settings']['duration_s']:g} |"
        )
    return "\n".join(lines) + "\n"


PAPER_COLORS = ("tab:red", "tab:blue", "tab:green", "tab:orange", "tab:purple", "tab:brown", "tab:gray")


def fig_power_comparison(runs: list[tuple[str, dict, Trajectory]], path: Path) -> None:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(8, 4))
    for (label, m, traj), color in zip(runs, PAPER_COLORS * 3, strict=False):
        t0 = m["settings"]["steady_window_s"][0]
        t_end = traj.t[1:]
        steady = t_end > t0
        p = traj.p_elec_w[:, 0].sum(-1)
        ax.plot(t_end[steady] - t0, p[steady], color=color, lw=0.9, label=f"{label}")
        mean = m["mean_power_w"]["mean"]
        if mean is not None:
            ax.axhline(mean, color=color, ls="--", lw=1.2, label=f"{label} mean {mean:.2f} W")
    ax.set_xlabel("time in the steady-state window [s]")
    ax.set_ylabel("electrical power, 4 motors [W]")
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncol=2, loc="upper right")
    ax.set_title("Power comparison (env 0 of each run; dashed: steady mean over all envs)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def fig_pitch_comparison(runs: list[tuple[str, dict, Trajectory]], path: Path) -> None:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6, 5))
    for (label, m, traj), color in zip(runs, PAPER_COLORS * 3, strict=False):
        t0 = m["settings"]["steady_window_s"][0]
        draw_pitch_cycles(ax, hop_cycles(traj, range(traj.num_envs), t0), color, label)
    ax.set_xlabel("pitch θ_y [deg]")
    ax.set_ylabel("dθ_y/dt [deg/s]")
    ax.set_title("Pitch phase portraits: mean cycle and 95 % band", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def compare(args: EvalArgs) -> str:
    """Evaluate (or load) every item of ``args.compare`` with the same settings; table and figures in ``args.out``."""
    check_args(args)
    out = Path(args.out)
    # every item is read or resolved before anything is evaluated or written: a typo in the last one costs nothing
    items: list[tuple[Path, tuple[dict, Trajectory | None] | None, PolicySource | None]] = []
    for item in args.compare:
        path = Path(item)
        is_result = (path.is_file() and path.suffix == ".json") or (path.is_dir() and (path / "metrics.json").is_file())
        items.append((path, _load_result(path), None) if is_result else (path, None, resolve_policy(item, args.task)))
    out.mkdir(parents=True, exist_ok=True)
    runs: list[tuple[str, dict, Trajectory | None]] = []
    used: set[str] = set()
    for _path, loaded, source in items:
        if loaded is not None:
            metrics, traj = loaded
            label = metrics["policy"]["label"]
        else:
            label = source.label
            sub = out / _slug(label)
            k = 2
            while sub.name in used:
                sub, k = out / f"{_slug(label)}_{k}", k + 1
            used.add(sub.name)
            metrics = evaluate(replace(args, out=sub, compare=[], checkpoint=None, policy=None), source)
            traj = metrics.pop("_trajectory")
        runs.append((label, metrics, traj))
    table = comparison_table([(label, m) for label, m, _ in runs])
    header = (
        f"Power comparison: v_x,cmd {runs[0][1]['command']['vx']} m/s, z_tgt {runs[0][1]['command']['z']} m, "
        f"{runs[0][1]['settings']['num_envs']} envs x {runs[0][1]['settings']['duration_s']:g} s, first "
        f"{100 * args.transient_fraction:.0f} % discarded; mean ± 95 % CI over envs; reduction = "
        "(P_row - P_ref) / P_row.\n\n"
    )
    (out / "comparison.md").write_text(header + table)
    with_traj = [(label, m, t) for label, m, t in runs if t is not None]
    if args.figures and with_traj:
        fig_power_comparison(with_traj, out / FIGURES["power_comparison"])
        fig_pitch_comparison(with_traj, out / FIGURES["pitch_phase_comparison"])
    return header + table


# -------------------------------------------------------------------------------------------------- main


def summary_line(metrics: dict) -> str:
    def g(key, digits=2):
        return _fmt(metrics[key], digits)

    return (
        f"power {g('mean_power_w')} W (flight {g('mean_power_flight_w')}, stance {g('mean_power_stance_w')}) | "
        f"v_x {g('vx_mean')} m/s (RMS err {g('vx_rms_error', 3)}) | z RMS err {g('z_rms_error', 3)} m | "
        f"apex {g('apex_height_mean', 3)} m (err {g('apex_height_error', 3)}) | hops {g('hop_frequency_hz')} Hz | "
        f"drift {g('lateral_drift_m', 3)} m ({g('drift_per_5m', 3)} per 5 m) | "
        f"heading {g('heading_change_rad', 3)} rad | falls {int(sum(metrics['falls']['per_env']))}"
    )


def mode_summary_line(metrics: dict, out: Path) -> str | None:
    """The one-line result of ``--grid`` (cells meeting all targets, grid.md) or ``--step`` (settle time); else None."""
    if "grid_summary" in metrics:
        cells = metrics["grid_summary"]["cells"]
        return (
            f"grid: {metrics['grid_cells_met']} of {len(cells)} cells meet all targets "
            f"(v_x, apex, no falls, hops); table in {out / 'grid.md'}"
        )
    if "step" in metrics:
        st = metrics["step"]
        return (
            f"step {st['v0']:g} -> {st['v1']:g} m/s at {st['t_step']:g} s: "
            f"settle time {_fmt(st['settle_time_s'], 2)} s ({sum(st['settled'])} of {len(st['settled'])} envs settled)"
        )
    return None


def main(argv: list[str] | None = None) -> int:
    from hopnewton import quiet_warp
    from hopnewton.cli import run_cli
    from hopnewton.model import AssetError
    from hopnewton.outputs import OutputError, check_output_dir

    def body():
        args = parse_args(argv)
        check_output_dir(args.out, args.overwrite)
        quiet_warp()
        if args.compare:
            print(compare(args), end="")
            print(f"[hopnewton] wrote {args.out / 'comparison.md'}")
        else:
            metrics = evaluate(args)
            print(f"[hopnewton] {metrics['policy']['label']}: {summary_line(metrics)}")
            mode_line = mode_summary_line(metrics, args.out)
            if mode_line:
                print(f"[hopnewton] {mode_line}")
            print(f"[hopnewton] wrote {args.out / 'metrics.json'} and {len(metrics['figures'])} figures")
            if "video" in metrics:
                v = metrics["video"]
                print(f"[hopnewton] wrote {v['path']}: env {v['env']}, {v['frames']} frames at {v['fps']:g} fps")

    return run_cli(body, (EvalError, AssetError, OutputError))
