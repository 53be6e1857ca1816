"""rsl-rl checkpoints, in one place: reading one (:func:`check_checkpoint`), the latest of a run directory by
:func:`iteration` (:func:`latest`, :func:`final_checkpoint`), loading one into a runner (:func:`load_checkpoint`),
the runner rebuilt around an env (:func:`build_runner`), and a checkpoint with its run's config.json
(:func:`load_run`) rebuilt as a one-env CPU runner holding its actor (:func:`rebuild_runner`, what the policy export
starts from). ``TrainError`` is here, below everything of training that raises it."""

from __future__ import annotations

import contextlib
import io
import json
import re
from pathlib import Path

from hopnewton.util.cli import best_line, first_line


class TrainError(RuntimeError):
    """A user error: printed as one line, exit status 2."""


def check_checkpoint(path: str) -> dict:
    """Load a checkpoint on the CPU or raise TrainError; nothing is written."""
    import torch

    p = Path(path)
    if not p.is_file():
        raise TrainError(f"checkpoint not found: {p}")
    try:
        ckpt = torch.load(p, map_location="cpu", weights_only=False)
    except Exception as exc:
        raise TrainError(f"cannot read checkpoint {p}: {first_line(exc)}") from None
    if not isinstance(ckpt, dict) or "actor_state_dict" not in ckpt:
        raise TrainError(f"{p} is not an rsl-rl checkpoint (no actor_state_dict)")
    return ckpt


def iteration(path: Path) -> int:
    """The iteration of ``model_<it>.pt`` (its digits; 0 without any)."""
    return int(re.sub(r"\D", "", path.stem) or 0)


def latest(run_dir: Path) -> Path | None:
    """The ``model_<it>.pt`` of ``run_dir`` with the highest iteration, or None without any."""
    ckpts = sorted(Path(run_dir).glob("model_*.pt"), key=iteration)
    return ckpts[-1] if ckpts else None


def final_checkpoint(run_dir: Path) -> Path:
    """The last ``model_<it>.pt`` of a run directory; TrainError without any."""
    ckpt = latest(run_dir)
    if ckpt is None:
        raise TrainError(f"no checkpoint in {run_dir}")
    return ckpt


def load_checkpoint(runner, path: str, device: str, weights_only: bool = False) -> None:
    """``runner.load`` (everything, or with ``weights_only`` the actor and critic) or TrainError when the
    checkpoint does not fit this task's networks."""
    load_cfg = {"actor": True, "critic": True} if weights_only else None
    try:
        runner.load(path, load_cfg=load_cfg, map_location=device)
    except (RuntimeError, KeyError, ValueError) as exc:
        raise TrainError(f"checkpoint {path} does not fit this task's networks: {first_line(exc)}") from None


def build_runner(env, ppo_cfg: dict, device: str):
    """rsl-rl's ``OnPolicyRunner`` around ``env`` with the PPO config ``ppo_cfg``, no log dir, its model summary
    kept off stdout: the actor and critic a checkpoint of that config loads into."""
    from rsl_rl.runners import OnPolicyRunner

    with contextlib.redirect_stdout(io.StringIO()):
        return OnPolicyRunner(env, ppo_cfg, None, device=device)


def load_run(checkpoint: Path):
    """(checkpoint dict, config.json dict, EnvConfig) of a training run's checkpoint; TrainError if any is unfit:
    the checkpoint is an rsl-rl checkpoint, and the ``config.json`` beside it a JSON object with a known task, an
    env section that fits the task's ``EnvConfig`` and a ``ppo`` section."""
    import tasks
    from hopnewton.rl.run_config import run_env_config

    ckpt = check_checkpoint(str(checkpoint))
    config_path = checkpoint.parent / "config.json"
    if not config_path.is_file():
        raise TrainError(f"no config.json beside {checkpoint}: cannot tell its task and PPO config")
    try:
        config = json.loads(config_path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise TrainError(f"cannot read {config_path}: {best_line(exc)}") from None
    if not isinstance(config, dict):
        raise TrainError(f"{config_path} is not a JSON object")
    task = config.get("task")
    if task not in tasks.TASKS:
        raise TrainError(f"{config_path}: unknown task {task!r}; available tasks: {', '.join(tasks.TASKS)}")
    for section in ("env", "ppo"):
        if not isinstance(config.get(section), dict):
            raise TrainError(f"{config_path} has no '{section}' section (a JSON object)")
    try:
        env_cfg = run_env_config(task, config["env"])
    except (TypeError, ValueError, AttributeError) as exc:
        raise TrainError(f"{config_path}: the env section does not fit task {task}: {best_line(exc)}") from None
    return ckpt, config, env_cfg


def rebuild_runner(checkpoint: Path, ckpt: dict, config: dict, env_cfg):
    """A one-env CPU runner (:func:`build_runner`) from the run's config with the checkpoint's actor weights loaded
    (strict: the same layer shapes); TrainError when the ``ppo`` section builds no runner or the weights do not fit."""
    from dataclasses import replace

    from hopnewton import quiet_warp
    from hopnewton.env.env import HopEnv

    quiet_warp()
    env = HopEnv(replace(env_cfg, num_envs=1, device="cpu"))
    try:
        runner = build_runner(env, config["ppo"], "cpu")
    except Exception as exc:  # rsl-rl raises KeyError, TypeError, ValueError ... for a malformed PPO section
        where = checkpoint.parent / "config.json"
        detail = f"{type(exc).__name__}: {best_line(exc)}"
        raise TrainError(f"the ppo section of {where} cannot build a runner: {detail}") from None
    try:
        runner.alg.load(ckpt, {"actor": True}, strict=True)
    except (RuntimeError, KeyError, ValueError) as exc:
        detail = best_line(exc, ("size mismatch", "Missing key", "Unexpected key"))
        raise TrainError(f"{checkpoint} does not fit the actor of its run's config.json: {detail}") from None
    return runner
