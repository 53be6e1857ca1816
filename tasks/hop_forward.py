"""hop_forward: the paper's full reward; v_x_cmd in [0, 2] m/s, z_tgt in [0.35, 0.65] m.

The recipe (docs/TRAINING.md, "hop_forward"): the forward-speed command curriculum on, a sharper speed-tracking
kernel (sigma_v 0.25 m/s instead of 0.5) and 1,500 iterations (147M env-steps) on one GPU.
"""

import dataclasses

from hopnewton.env_config import EnvConfig
from tasks.ppo import default_budget, default_ppo


def command_env_config() -> EnvConfig:
    """The task itself: its command ranges, with the shared reward and physics defaults. The ablation tasks start
    from this (they are still trained with the shared 280-iteration recipe: docs/TRAINING.md)."""
    return EnvConfig(vx_cmd_range=(0.0, 2.0), z_tgt_range=(0.35, 0.65))


def env_config() -> EnvConfig:
    cfg = command_env_config()
    cfg.curriculum.enabled = True
    cfg.reward.sigma_v = 0.25
    return cfg


def ppo_config() -> dict:
    return default_ppo()


def budget():
    # on a CPU: 800 iterations (about 5.5 min on 2 cores) from the committed hop_in_place policy (docs/TRAINING.md)
    return dataclasses.replace(
        default_budget(), max_iterations=1500, cpu_init_from="hop_in_place", cpu_max_iterations=800
    )
