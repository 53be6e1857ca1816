"""rsl-rl checkpoints, in one place: reading one (:func:`check_checkpoint`), the latest of a run directory
(:func:`latest`, :func:`final_checkpoint`), loading one into a runner (:func:`load_checkpoint`) and the runner
rebuilt around an env (:func:`build_runner`). ``TrainError`` is here, below everything of training that raises it."""

from __future__ import annotations

import contextlib
import io
import re
from pathlib import Path

from hopnewton.util.cli import first_line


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


def _iteration(path: Path) -> int:
    """The iteration of ``model_<it>.pt`` (its digits; 0 without any)."""
    return int(re.sub(r"\D", "", path.stem) or 0)


def latest(run_dir: Path) -> Path | None:
    """The ``model_<it>.pt`` of ``run_dir`` with the highest iteration, or None without any."""
    ckpts = sorted(Path(run_dir).glob("model_*.pt"), key=_iteration)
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
