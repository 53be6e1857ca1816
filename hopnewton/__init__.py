"""hopnewton: a GPU-batched Warp/Newton simulator and PPO stack for a monopedal hopping quadcopter."""

from pathlib import Path

__version__ = "0.1.0"

PACKAGE_DIR = Path(__file__).resolve().parent
IN_CHECKOUT = (PACKAGE_DIR.parent / "pyproject.toml").is_file()
"""Imported from a clone (or an editable install of one), not from an installed wheel."""
REPO_ROOT = PACKAGE_DIR.parent if IN_CHECKOUT else Path.cwd()
"""The clone; for an installed wheel the working directory. Outputs (logs/, out/) go under it."""
DATA_ROOT = PACKAGE_DIR.parent if IN_CHECKOUT else PACKAGE_DIR
"""Where the asset, the committed models and the floor table are: the clone's usd/, models/ and docs/, or the wheel's
copies of them (hopnewton/assets/, hopnewton/models/ and hopnewton/data/, links into the clone that the wheel build
resolves: pyproject.toml)."""
DEFAULT_ASSET = DATA_ROOT / ("usd" if IN_CHECKOUT else "assets") / "hopper.usda"
MODELS_DIR = DATA_ROOT / "models"
FLOOR_TABLE = DATA_ROOT / ("docs" if IN_CHECKOUT else "data") / "optimal_floor.json"
"""The power floor of each command (``scripts/optimal_hop.py --grid`` / ``--cells ... --floor-json``, docs/OPTIMAL.md),
against which evaluation reports a policy's power (``hopnewton.eval.metrics.power_floor``)."""
G = 9.81
"""Gravity [m/s^2]: the magnitude usd/author_hopper.py writes into the asset's physics scene (tests/test_asset.py
checks that Newton's model uses it); every analytic formula, reward and controller takes it from here."""


def quiet_warp() -> None:
    """Silence Warp's per-module load lines (Warp 1.19 ignores ``config.quiet``; ``log_level`` works)."""
    import warp as wp

    wp.config.quiet = True
    wp.config.log_level = wp.LOG_WARNING
