"""hop_forward_no_eff: the ablation without the wasted-power penalty (w_waste, the paper's w_cost, = 0).

The task's name comes from the paper's efficiency cost (it names the committed model and its records); the term it
drops is ``waste`` in the config, the kernel and the logs."""

from tasks import hop_forward
from tasks.ppo import default_budget, default_ppo


def env_config():
    cfg = hop_forward.ablation_base()
    cfg.reward.w_waste = 0.0
    return cfg


def ppo_config() -> dict:
    return default_ppo()


def budget():
    return default_budget()
