"""Task registry: one small module per task, each with ``env_config()`` and ``ppo_config()``.

``load(name)`` returns ``(EnvConfig, ppo dict)``; ``TASKS`` lists the names.
"""

from __future__ import annotations

import importlib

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
    if name not in TASKS:
        raise UnknownTaskError(f"unknown task '{name}'; available tasks: {', '.join(TASKS)}")
    module = importlib.import_module(f"tasks.{name}")
    return module.env_config(), module.ppo_config()
