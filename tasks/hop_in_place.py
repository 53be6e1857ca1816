"""hop_in_place: the full reward with v_x_cmd = 0."""

import dataclasses

from hopnewton.env.config import EnvConfig
from tasks.ppo import default_budget, default_ppo


def env_config() -> EnvConfig:
    return EnvConfig(vx_cmd_range=(0.0, 0.0), z_tgt_range=(0.35, 0.65))


def ppo_config() -> dict:
    return default_ppo()


def budget():
    # on a CPU: 800 iterations (about 5.5 min on 2 cores) from the committed hop_in_place policy (docs/TRAINING.md)
    return dataclasses.replace(default_budget(), cpu_init_from="hop_in_place", cpu_max_iterations=800)
