"""hop_forward: the paper's full reward; v_x_cmd in [0, 2] m/s, z_tgt in [0.35, 0.65] m."""

import dataclasses

from hopnewton.env.config import EnvConfig
from tasks.ppo import default_budget, default_ppo


def ablation_base() -> EnvConfig:
    """The paper's command ranges with the reward defaults, no command curriculum: the config the committed ablations
    (hop_forward_naive, _no_eff, _no_phase) take their one change from, and trained with for 280 iterations."""
    return EnvConfig(vx_cmd_range=(0.0, 2.0), z_tgt_range=(0.35, 0.65))


def env_config() -> EnvConfig:
    """Today's default (s6's r10_bias02) trained on apex targets from 0.30 m, not 0.35: the grid's 0.35-m row is the
    training box's edge, where the committed policy falls and runs slow; evaluation keeps the paper's 0.35-0.65 m.
    In s10's warm pre-check (400 CPU iterations at a fixed 1e-4 from the committed policy), over two seeds: 11.0
    of 15 cells at 2.15 W at the headline, against the control's 12.5 at 2.22 W (seed 0 alone: 12, 2.07 W)."""
    cfg = ablation_base()
    cfg.curriculum.enabled = True
    cfg.curriculum.start_vx = 0.5
    cfg.curriculum.step_vx = 0.5
    cfg.reward.sigma_v = 0.35
    cfg.curriculum.max_vx_bias = 0.2
    cfg.reward.w_waste = 1.0
    cfg.z_tgt_range = (0.30, 0.65)
    return cfg


def ppo_config() -> dict:
    return default_ppo()


def budget():
    # on a GPU: 1,200 iterations of 4096 envs x 24 steps = 118M env-steps, from scratch
    # on a CPU: 800 iterations (about 5.5 min on 2 cores) from the committed hop_in_place policy (docs/TRAINING.md)
    return dataclasses.replace(
        default_budget(), max_iterations=1200, cpu_init_from="hop_in_place", cpu_max_iterations=800
    )
