"""hop_forward_no_phase: the ablation without the phase-consistency reward (w_p = 0)."""

from tasks import hop_forward
from tasks.ppo import default_budget, default_ppo


def env_config():
    cfg = hop_forward.ablation_base()
    cfg.reward.w_phase = 0.0
    return cfg


def ppo_config() -> dict:
    return default_ppo()


def budget():
    return default_budget()
