"""A training run's ``config.json`` read back: the env config the policy was trained with, on this checkout's asset.

How a saved config is read over the task's defaults (renamed and added fields) is ``tasks.load(name, saved=...)``
and :mod:`hopnewton.util.config_tree`; what is specific to a run is where its asset lies.
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from hopnewton.env.config import EnvConfig


def run_env_config(task: str, run_env: dict | None) -> EnvConfig:
    """The task's EnvConfig with a training run's ``config.json`` "env" section applied (the physics the policy was
    trained with). A run trained in another checkout (e.g. on a GPU host) names that checkout's asset: when that
    file is not here, this checkout's ``usd/hopper.usda`` is used and a note is printed."""
    import tasks
    from hopnewton import DEFAULT_ASSET

    env_cfg, _ = tasks.load(task, saved={"env": run_env})
    asset = Path(env_cfg.sim.asset)
    if not asset.is_absolute():  # stored relative to the project (hopnewton.rl.train.portable_path)
        from hopnewton import DATA_ROOT, IN_CHECKOUT

        if not IN_CHECKOUT and asset.parts[0] == "usd":  # a clone's run, read by an installed wheel
            asset = Path("assets", *asset.parts[1:])
        asset = DATA_ROOT / asset
        env_cfg = dataclasses.replace(env_cfg, sim=dataclasses.replace(env_cfg.sim, asset=asset))
    if not asset.is_file() and asset.name == DEFAULT_ASSET.name and DEFAULT_ASSET.is_file():
        print(f"note: {asset} not found; using {DEFAULT_ASSET}", file=sys.stderr)
        env_cfg = dataclasses.replace(env_cfg, sim=dataclasses.replace(env_cfg.sim, asset=DEFAULT_ASSET))
    return env_cfg
