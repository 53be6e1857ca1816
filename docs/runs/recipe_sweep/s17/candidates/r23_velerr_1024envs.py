"""hop_forward: the paper's full reward; v_x_cmd in [0, 2] m/s, z_tgt in [0.35, 0.65] m."""

import dataclasses

from hopnewton.env.config import EnvConfig
from tasks.ppo import default_budget, default_ppo


def ablation_base() -> EnvConfig:
    """The paper's command ranges with the reward defaults, no command curriculum: the config the committed ablations
    (hop_forward_naive, _no_eff, _no_phase) take their one change from, and trained with for 280 iterations."""
    return EnvConfig(vx_cmd_range=(0.0, 2.0), z_tgt_range=(0.35, 0.65))


def env_config() -> EnvConfig:
    """s16's r21 (today's default, s10's r14, with the linear speed-error cost ``w_vel_err`` 2 per m/s held off until
    the command bound first reaches 1.0 m/s), unchanged; what s17 changes is the budget below."""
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
    # on a GPU: 2,400 iterations of 1024 envs x 24 steps = 59M env-steps, from scratch: twice the PPO updates of r21's
    # 1,200 iterations of 4096 envs on half the env-steps (s16's r21 continued on 512 CPU envs to iteration 2,380 met
    # 11 of 15 cells at 2.10 W); alone on one H100 a 1024-env PPO iteration takes 0.276 s (docs/PERFORMANCE.md), 2,000
    # of them 9.2 min
    # on a CPU: 800 iterations (about 5.5 min on 2 cores) from the committed hop_in_place policy (docs/TRAINING.md)
    return dataclasses.replace(
        default_budget(),
        max_iterations=2400,
        cuda_num_envs=1024,
        cpu_init_from="hop_in_place",
        cpu_max_iterations=800,
    )
