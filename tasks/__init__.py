"""Task registry: one small module per task, each with ``env_config()``, ``ppo_config()`` and ``budget()``.

``load(name, overrides)`` returns ``(EnvConfig, ppo dict)``: the one way training, evaluation, reproduce, the sweep,
the benchmark and the fuzzer get a task's configs (as MuJoCo Playground's ``registry.load``). ``budget(name)`` is
the task's training budget; ``TASKS`` lists the names. A task's three functions together are its recipe:
``python scripts/train.py --task NAME`` on one GPU with no option that changes the training trains the policy
committed under ``models/NAME/``.
"""

from __future__ import annotations

import importlib
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from hopnewton.util.config_tree import OverrideError, apply_override, from_jsonable

if TYPE_CHECKING:  # importing the registry (TASKS, e.g. for a CLI's choices) stays light
    from hopnewton.env.config import EnvConfig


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


def default_config(name: str) -> tuple[EnvConfig, dict]:
    """(env config, PPO config) as task ``name``'s module defines them, fresh objects."""
    module = _module(name)
    return module.env_config(), module.ppo_config()


def load(
    name: str,
    overrides: Iterable[str] = (),
    *,
    config: tuple[EnvConfig, dict] | None = None,
    saved: Mapping[str, Any] | None = None,
) -> tuple[EnvConfig, dict]:
    """(env config, PPO config) of task ``name``, built in three steps:

    1. ``config``, an (EnvConfig, PPO dict) pair made from this task's ``default_config`` (e.g. with a trainer's
       ``--num-envs`` and presets); None: ``default_config(name)``.
    2. ``saved``, a run's ``config.json`` (its "env" and "ppo" sections; one left out or empty keeps step 1's): the
       saved env section read over the env config (fields renamed since under their new names, with a one-line
       note; ``hopnewton.util.config_tree.from_jsonable``; TypeError / ValueError if it does not fit), the saved
       PPO dict in place of the PPO config.
    3. ``overrides``, ``key=value`` strings rooted at ``env.`` or ``ppo.`` (``env.reward.w_waste=0.5``), in order.

    Raises UnknownTaskError for a name not in TASKS and OverrideError naming the override that does not apply.
    """
    if config is None:
        config = default_config(name)
    else:
        _module(name)  # the name is checked either way
    env_cfg, ppo_cfg = config
    if saved:
        if saved.get("env"):
            env_cfg = from_jsonable(env_cfg, saved["env"])
        ppo_cfg = saved.get("ppo") or ppo_cfg
    if isinstance(overrides, str):
        raise OverrideError(f"overrides must be a list of key=value strings, got the string {overrides!r}")
    root = {"env": env_cfg, "ppo": ppo_cfg}
    for item in overrides:
        apply_override(root, item)
    return root["env"], root["ppo"]


def budget(name: str) -> TrainBudget:
    """The default training budget of task ``name``."""
    return _module(name).budget()


def _module(name: str):
    if name not in TASKS:
        raise UnknownTaskError(f"unknown task '{name}'; available tasks: {', '.join(TASKS)}")
    return importlib.import_module(f"tasks.{name}")
