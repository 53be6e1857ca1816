"""PPO configurations (rsl-rl 5.5 runner dicts) shared by the tasks.

``paper_ppo`` maps the paper's Table II (Stable-Baselines3) onto rsl-rl; ``default_ppo`` is what
trains best at GPU scale (thousands of envs) and is every task's default. Differences from SB3
that rsl-rl cannot express are listed in docs/TRAINING.md.
"""

from __future__ import annotations


def _models(init_std: float) -> dict:
    mlp = {"class_name": "MLPModel", "hidden_dims": [128, 128], "activation": "tanh", "obs_normalization": True}
    actor = dict(mlp, distribution_cfg={"class_name": "GaussianDistribution", "init_std": init_std, "std_type": "log"})
    return {"actor": actor, "critic": dict(mlp)}


def default_budget():
    """Every task's budget: 280 iterations of 4096 envs x 24 steps = 27.5M env-steps on one GPU (322-340 s each with
    all five tasks side by side on one H100, models/<task>/record.json); 64 envs on a CPU."""
    from tasks import TrainBudget

    return TrainBudget(max_iterations=280)


def default_ppo() -> dict:
    """Many envs, short rollouts, adaptive learning rate (the Isaac Lab / legged_gym recipe)."""
    return {
        "num_steps_per_env": 24,
        "save_interval": 100,
        "obs_groups": {"actor": ["policy"], "critic": ["critic"]},
        "logger": "tensorboard",
        "check_for_nan": False,  # the env resets non-finite states itself and counts them
        "algorithm": {
            "class_name": "PPO",
            "learning_rate": 1.0e-3,
            "schedule": "adaptive",
            "desired_kl": 0.01,
            "num_learning_epochs": 5,
            "num_mini_batches": 4,
            "clip_param": 0.2,
            "use_clipped_value_loss": True,
            "value_loss_coef": 1.0,
            "entropy_coef": 0.005,
            "gamma": 0.99,
            "lam": 0.95,
            "max_grad_norm": 1.0,
        },
        **_models(init_std=0.5),
    }


def paper_ppo(num_envs: int = 8) -> dict:
    """Table II: buffer 4096 = num_envs x num_steps_per_env, batch 512 (8 minibatches), 10 epochs,
    lr 1e-4 fixed, gamma 0.99, lambda 0.95, clip 0.2, entropy 0.01, MLP [128, 128] tanh; SB3's
    value coefficient 0.5, grad clip 0.5, no value clipping, per-minibatch advantage normalization."""
    cfg = default_ppo()
    cfg["num_steps_per_env"] = max(1, 4096 // num_envs)
    cfg["algorithm"].update(
        learning_rate=1.0e-4,
        schedule="fixed",
        num_learning_epochs=10,
        num_mini_batches=8,
        use_clipped_value_loss=False,
        value_loss_coef=0.5,
        entropy_coef=0.01,
        max_grad_norm=0.5,
        normalize_advantage_per_mini_batch=True,
    )
    cfg.update(_models(init_std=1.0))
    return cfg
