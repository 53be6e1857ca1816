"""One set of metric names for training and evaluation (hopnewton/env/metric_names.py): what the env logs, what the
runner writes to progress.csv, and the evaluation metric that stands for each episode metric."""

import csv

import pytest
import torch

from hopnewton import REPO_ROOT
from hopnewton.env.metric_names import EPISODE_METRICS, METRIC_NAMES, SCALAR_METRICS, log_key


def test_each_episode_metric_names_an_evaluation_metric():
    assert len(set(METRIC_NAMES)) == len(METRIC_NAMES) and len(set(SCALAR_METRICS)) == len(SCALAR_METRICS)
    for m in EPISODE_METRICS:
        assert m.evaluation in SCALAR_METRICS, m.name


def test_the_env_logs_each_episode_metric_under_its_key():
    from hopnewton.env.config import EnvConfig
    from hopnewton.env.env import HopEnv

    env = HopEnv(EnvConfig(num_envs=2, seed=1))
    env.episode_length_buf = torch.tensor([env.max_episode_length - 1, 3], dtype=torch.int32)
    _, _, dones, extras = env.step(torch.zeros(2, 4))
    assert dones.tolist() == [1, 0]
    logged = sorted(k for k in extras["log"] if k.startswith("Metrics/"))
    assert logged == sorted(log_key(name) for name in METRIC_NAMES)
    assert all(len(extras["log"][log_key(name)]) == 1 for name in METRIC_NAMES)  # the one finished episode


@pytest.mark.parametrize("task", ["hop_forward", "hop_in_place"])
def test_the_runner_writes_the_committed_models_progress_columns(task, tmp_path):
    """progress.csv has the columns of the committed models' (the report and the sweep read them by name), each
    episode metric the iteration's mean of its logged values."""
    from hopnewton.rl.runner import ProgressLogger

    ppo_cfg = {"algorithm": {}, "num_steps_per_env": 24}
    logger = ProgressLogger(None, ppo_cfg, {}, 4, False, 1, 0, "cpu", total_iterations=1)  # 4 envs, one CPU rank
    values = {name: torch.tensor([float(k), k + 2.0]) for k, name in enumerate(METRIC_NAMES)}
    logger.ep_extras = [{log_key(name): v for name, v in values.items()}, {"Curriculum/vx_cmd_max": torch.tensor(0.5)}]
    logger.log(0, 0, 1, 1.0, 1.0, {}, 1e-3, torch.ones(4), None)
    logger.write_csv(tmp_path / "progress.csv")
    with (tmp_path / "progress.csv").open() as f:
        (row,) = list(csv.DictReader(f))
    with (REPO_ROOT / "models" / task / "progress.csv").open() as f:
        assert list(row) == next(csv.reader(f))
    assert {name: float(row[name]) for name in METRIC_NAMES} == {n: float(v.mean()) for n, v in values.items()}
    assert float(row["vx_cmd_max"]) == 0.5
    # a run with the energy curriculum adds its waste factor; a part resumed from a run without it still writes
    logger.ep_extras = [{"Curriculum/waste_scale": torch.tensor(0.75)}]
    logger.log(1, 0, 2, 1.0, 1.0, {}, 1e-3, torch.ones(4), None)
    logger.write_csv(tmp_path / "progress.csv")
    with (tmp_path / "progress.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert list(rows[1])[-1] == "waste_scale" and float(rows[1]["waste_scale"]) == 0.75 and rows[0]["waste_scale"] == ""
