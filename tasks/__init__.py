"""Task registry: one small module per task, each with ``env_config()``, ``ppo_config()`` and ``budget()``.

``load(name)`` returns ``(EnvConfig, ppo dict)``, ``budget(name)`` the task's training budget; ``TASKS`` lists
the names. A task's three functions together are its recipe: ``python scripts/train.py --task NAME`` on one GPU
with no option that changes the training trains the policy committed under ``models/NAME/``.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass


@dataclass(frozen=True)
class TrainBudget:
    """How long a task trains by default, and on how many envs."""

    max_iterations: int
    """PPO iterations (each ``num_envs x num_steps_per_env`` env-steps)."""
    cuda_num_envs: int = 4096
    cpu_num_envs: int = 64
    cpu_max_iterations: int | None = None
    """PPO iterations of a CPU run that starts from ``cpu_init_from`` (None: ``max_iterations``)."""
    cpu_init_from: str | None = None
    """On a CPU, start from the actor and critic of this task's committed policy (``models/<task>/``), the way
    Isaac Lab offers pretrained checkpoints: a 2-core CPU cannot learn to hop from scratch in minutes. None: from
    scratch. On a GPU every task starts from scratch (the recipe that makes the committed models)."""


TASKS: tuple[str, ...] = (
    "hop_forward",
    "hop_in_place",
    "hop_forward_naive",
    "hop_forward_no_eff",
    "hop_forward_no_phase",
)


class UnknownTaskError(KeyError):
    def __str__(self) -> str:
        return self.args[0]


def load(name: str):
    """(env config, PPO config) of task ``name``."""
    module = _module(name)
    return module.env_config(), module.ppo_config()


def budget(name: str) -> TrainBudget:
    """The default training budget of task ``name``."""
    return _module(name).budget()


def _module(name: str):
    if name not in TASKS:
        raise UnknownTaskError(f"unknown task '{name}'; available tasks: {', '.join(TASKS)}")
    return importlib.import_module(f"tasks.{name}")
