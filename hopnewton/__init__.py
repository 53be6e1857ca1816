"""hopnewton: a GPU-batched Warp/Newton simulator and PPO stack for a monopedal hopping quadcopter."""

from pathlib import Path

__version__ = "0.1.0"

REPO_ROOT = Path(__file__).resolve().parent.parent
DEFAULT_ASSET = REPO_ROOT / "usd" / "hopper.usda"
G = 9.81
"""Gravity [m/s^2]: the magnitude usd/author_hopper.py writes into the asset's physics scene (tests/test_asset.py
checks that Newton's model uses it); every analytic formula, reward and controller takes it from here."""


def quiet_warp() -> None:
    """Silence Warp's per-module load lines (Warp 1.19 ignores ``config.quiet``; ``log_level`` works)."""
    import warp as wp

    wp.config.quiet = True
    wp.config.log_level = wp.LOG_WARNING
