"""hop_forward: the paper's full reward; v_x_cmd in [0, 2] m/s, z_tgt in [0.35, 0.65] m."""

import dataclasses

from hopnewton.env.config import EnvConfig
from tasks.ppo import default_budget, default_ppo


def ablation_base() -> EnvConfig:
    """The paper's command ranges with the reward defaults, no command curriculum: the config the committed ablations
    (hop_forward_naive, _no_eff, _no_phase) take their one change from, and trained with for 280 iterations."""
    return EnvConfig(vx_cmd_range=(0.0, 2.0), z_tgt_range=(0.35, 0.65))


def env_config() -> EnvConfig:
    """s15's r19 (today's default, s10's r14, with the linear speed-error cost ``w_vel_err`` 2 per m/s) with the cost
    held off until the command curriculum's bound first rises to 1.0 m/s (``curriculum.vel_err_from_vx``): from
    scratch on the GPU, r19 with the cost from the start never left the falling mode (both seeds, 1,200 iterations,
    the bound at 0.5 m/s throughout), while from policies that hop the cost met more cells (s14's warm checks)."""
    cfg = ablation_base()
    cfg.curriculum.enabled = True
    cfg.curriculum.start_vx = 0.5
    cfg.curriculum.step_vx = 0.5
    cfg.reward.sigma_v = 0.35
    cfg.curriculum.max_vx_bias = 0.2
    cfg.reward.w_waste = 1.0
    cfg.reward.w_vel_track = 1.0
    cfg.reward.w_vel_stride = 2.0
    cfg.reward.w_vel_err = 2.0
    cfg.curriculum.vel_err_from_vx = 1.0
    return cfg


def ppo_config() -> dict:
    return default_ppo()


def budget():
    # on a GPU: 1,200 iterations of 4096 envs x 24 steps = 118M env-steps, from scratch
    # on a CPU: 800 iterations (about 5.5 min on 2 cores) from the committed hop_in_place policy (docs/TRAINING.md)
    return dataclasses.replace(
        default_budget(), max_iterations=1200, cpu_init_from="hop_in_place", cpu_max_iterations=800
    )
