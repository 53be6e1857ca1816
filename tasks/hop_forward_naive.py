"""hop_forward_naive: the ablation with r_naive (height tracking) in place of r_manifold."""

from tasks import hop_forward
from tasks.ppo import default_budget, default_ppo


def env_config():
    cfg = hop_forward.ablation_base()
    cfg.reward.w_naive, cfg.reward.w_manifold = cfg.reward.w_manifold, 0.0
    return cfg


def ppo_config() -> dict:
    return default_ppo()


def budget():
    return default_budget()
