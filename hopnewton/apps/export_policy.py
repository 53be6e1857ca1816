"""Checkpoint -> TorchScript + ONNX policy, behind ``scripts/export_policy.py``, with every input checked first.

``python scripts/export_policy.py RUN/model_N.pt [OUT_DIR] [--overwrite]`` writes ``policy.pt``, ``policy.onnx``
and ``metadata.json`` (:func:`hopnewton.rl.export.export_policy`) into OUT_DIR, by default ``exported_<stem>/``
beside the checkpoint. Before anything is written it checks, each failure one line and exit status 2: OUT_DIR
can be created and is empty (or ``--overwrite``); the checkpoint is an rsl-rl checkpoint; the run's
``config.json`` is a JSON object with a known task, an env section that fits the task's ``EnvConfig`` and a PPO
section rsl-rl can build an actor from; and that actor takes the checkpoint's weights (same layer shapes).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

from tyro.conf import Positional, arg

from hopnewton.util.cli import best_line


class ExportError(ValueError):
    """A checkpoint or run config that cannot be exported: printed as one line, exit status 2."""


def default_out_dir(checkpoint: Path) -> Path:
    return checkpoint.parent / f"exported_{checkpoint.stem}"


def load_run(checkpoint: Path):
    """(checkpoint dict, config.json dict, EnvConfig) of a training run's checkpoint; ExportError if any is unfit."""
    import tasks
    from hopnewton.rl.checkpoints import TrainError, check_checkpoint
    from hopnewton.rl.run_config import run_env_config

    try:
        ckpt = check_checkpoint(str(checkpoint))
    except TrainError as exc:
        raise ExportError(str(exc)) from None
    config_path = checkpoint.parent / "config.json"
    if not config_path.is_file():
        raise ExportError(f"no config.json beside {checkpoint}: cannot tell its task and PPO config")
    try:
        config = json.loads(config_path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ExportError(f"cannot read {config_path}: {best_line(exc)}") from None
    if not isinstance(config, dict):
        raise ExportError(f"{config_path} is not a JSON object")
    task = config.get("task")
    if task not in tasks.TASKS:
        raise ExportError(f"{config_path}: unknown task {task!r}; available tasks: {', '.join(tasks.TASKS)}")
    for section in ("env", "ppo"):
        if not isinstance(config.get(section), dict):
            raise ExportError(f"{config_path} has no '{section}' section (a JSON object)")
    try:
        env_cfg = run_env_config(task, config["env"])
    except (TypeError, ValueError, AttributeError) as exc:
        raise ExportError(f"{config_path}: the env section does not fit task {task}: {best_line(exc)}") from None
    return ckpt, config, env_cfg


def rebuild_runner(checkpoint: Path, ckpt: dict, config: dict, env_cfg):
    """A one-env CPU OnPolicyRunner built from the run's config with the checkpoint's actor weights loaded."""
    from dataclasses import replace

    from hopnewton import quiet_warp
    from hopnewton.env.env import HopEnv
    from hopnewton.rl.checkpoints import build_runner

    quiet_warp()
    env = HopEnv(replace(env_cfg, num_envs=1, device="cpu"))
    try:
        runner = build_runner(env, config["ppo"], "cpu")
    except Exception as exc:  # rsl-rl raises KeyError, TypeError, ValueError ... for a malformed PPO section
        where = checkpoint.parent / "config.json"
        detail = f"{type(exc).__name__}: {best_line(exc)}"
        raise ExportError(f"the ppo section of {where} cannot build a runner: {detail}") from None
    try:
        runner.alg.load(ckpt, {"actor": True}, strict=True)
    except (RuntimeError, KeyError, ValueError) as exc:
        detail = best_line(exc, ("size mismatch", "Missing key", "Unexpected key"))
        raise ExportError(f"{checkpoint} does not fit the actor of its run's config.json: {detail}") from None
    return runner


def export(checkpoint: str | Path, out_dir: str | Path | None = None, overwrite: bool = False) -> dict[str, Path]:
    """Check everything, then export; returns the paths of the TorchScript ("jit") and ONNX ("onnx") files."""
    from hopnewton.rl.export import export_policy
    from hopnewton.util.outputs import check_output_dir

    checkpoint = Path(checkpoint)
    out_dir = Path(out_dir) if out_dir is not None else default_out_dir(checkpoint)
    check_output_dir(out_dir, overwrite, "OUT_DIR")
    ckpt, config, env_cfg = load_run(checkpoint)
    runner = rebuild_runner(checkpoint, ckpt, config, env_cfg)
    return export_policy(runner, out_dir, config["task"], env_cfg)


@dataclass
class ExportPolicyArgs:
    """Export a training checkpoint as TorchScript + ONNX (observation -> throttle)."""

    checkpoint: Annotated[Positional[Path], arg(metavar="CHECKPOINT")]
    """RUN/model_N.pt (its folder holds the run's config.json)."""
    out_dir: Annotated[Positional[Path | None], arg(metavar="OUT_DIR")] = None
    """Output folder (default: exported_<stem>/ beside the checkpoint)."""
    overwrite: bool = False
    """Write into OUT_DIR even if it is not empty."""


def main(argv: list[str] | None = None) -> int:
    from hopnewton.physics.asset import AssetError
    from hopnewton.util.cli import parse, run_cli
    from hopnewton.util.outputs import OutputError

    a = parse(ExportPolicyArgs, argv)

    def body():
        paths = export(a.checkpoint, a.out_dir, a.overwrite)
        print(f"wrote {paths['jit']} and {paths['onnx']}")

    return run_cli(body, (ExportError, OutputError, AssetError))
