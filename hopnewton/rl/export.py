"""The exported policy: observation -> throttle, with the env's action mapping inside.

The env maps a policy action a to ``throttle = clip((a + 1) / 2, 0, 1)`` (hopnewton/env/env.py,
``map_actions_kernel`` + ``sanitize_throttle_kernel``); :func:`actions_to_throttle` is the same
mapping in torch, and :class:`ThrottlePolicy` wraps an rsl-rl actor with it for export.
"""

from __future__ import annotations

import torch
from torch import nn

from hopnewton.env.observations import OBS_DIM, OBS_LAYOUT

ACTION_MAPPING = "throttle = clip((a + 1) / 2, 0, 1); non-finite a -> 0"


def actions_to_throttle(actions: torch.Tensor) -> torch.Tensor:
    """The env's mapping: finiteness is judged before the clamp (the env's kernel sees +inf as non-finite -> 0)."""
    raw = 0.5 * (actions + 1.0)
    return torch.where(torch.isfinite(raw), torch.clamp(raw, 0.0, 1.0), torch.zeros_like(raw))


class ThrottlePolicy(nn.Module):
    """``actor(obs)`` (deterministic mean action, normalizer included) followed by the action mapping."""

    def __init__(self, actor: nn.Module):
        super().__init__()
        self.actor = actor

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return actions_to_throttle(self.actor(obs))


def policy_metadata(task: str, env_cfg) -> dict:
    return {
        "task": task,
        "obs_dim": OBS_DIM,
        "obs_layout": [[f.name, f.columns.start, f.columns.stop, f.unit, f.frame] for f in OBS_LAYOUT],
        "action_dim": 4,
        "output": "throttle in [0, 1] per rotor, rotor order = hopnewton:rotorIndex of usd/hopper.usda",
        "action_mapping": ACTION_MAPPING,
        "control_dt_s": env_cfg.sim.control_dt_s,
        "vx_cmd_range": list(env_cfg.vx_cmd_range),
        "z_tgt_range": list(env_cfg.z_tgt_range),
    }
