"""hop_forward: the paper's full reward; v_x_cmd in [0, 2] m/s, z_tgt in [0.35, 0.65] m."""

import dataclasses

from hopnewton.env.config import EnvConfig
from tasks.ppo import default_budget, default_ppo


def ablation_base() -> EnvConfig:
    """The paper's command ranges with the reward defaults, no command curriculum: the config the committed ablations
    (hop_forward_naive, _no_eff, _no_phase) take their one change from, and trained with for 280 iterations."""
    return EnvConfig(vx_cmd_range=(0.0, 2.0), z_tgt_range=(0.35, 0.65))


def env_config() -> EnvConfig:
    """Today's default (s6's r10_bias02) with twice the tracking weight (reward.w_vel_track 6, not 3): the default
    still runs 0.08 m/s slow at the 1.5 m/s headline and 0.19 m/s slow at (2, 0.35); running 0.15 m/s slow costs
    3 (1 - exp(-(0.15/0.35)^2)) = 0.50 per step at weight 3, about what the waste weight charges for the power the
    last 0.15 m/s needs, and 1.01 at weight 6."""
    cfg = ablation_base()
    cfg.curriculum.enabled = True
    cfg.curriculum.start_vx = 0.5
    cfg.curriculum.step_vx = 0.5
    cfg.reward.sigma_v = 0.35
    cfg.curriculum.max_vx_bias = 0.2
    cfg.reward.w_waste = 1.0
    cfg.reward.w_vel_track = 6.0
    return cfg


def ppo_config() -> dict:
    return default_ppo()


def budget():
    # on a GPU: 1,200 iterations of 4096 envs x 24 steps = 118M env-steps, from scratch
    # on a CPU: 800 iterations (about 5.5 min on 2 cores) from the committed hop_in_place policy (docs/TRAINING.md)
    return dataclasses.replace(
        default_budget(), max_iterations=1200, cpu_init_from="hop_in_place", cpu_max_iterations=800
    )
