"""``studies.bc.floor_bc``: the floor hops' replay as (observation, action) pairs, the clone that imitates them, the
checkpoint ``scripts/train.py --init-from`` loads, and the CLI's one-line errors."""

import json

import numpy as np
import pytest

from hopnewton import FLOOR_TABLE
from hopnewton.env.observations import OBS_LAYOUT


def _columns(name):
    return next(f.columns for f in OBS_LAYOUT if f.name == name)


@pytest.fixture(scope="module")
def cells():
    from studies.bc.floor_bc import floor_cells

    table = json.loads(FLOOR_TABLE.read_text())
    found = floor_cells(table)
    assert len(found) == sum(bool(c.get("feasible", True)) for c in table["details"])
    # two cells of the grid: in place and the headline
    two = [c for c in found if (c.vx_cmd_m_s, c.z_m) in ((0.0, 0.35), (1.5, 0.4))]
    assert len(two) == 2
    return two


@pytest.fixture(scope="module")
def data(cells):
    from studies.bc.floor_bc import floor_data

    return floor_data(cells, hops=1)


def test_one_period_per_cell_with_its_command_and_the_hops_throttles(cells, data):
    from hopnewton.tools.optimal.apex_hops import ApexHopper
    from hopnewton.tools.optimal.problem import throttles

    group = ApexHopper("cpu").group
    assert not data["fell"].any()  # the optimized hop's first period stands in MuJoCo (docs/OPTIMAL.md)
    for i, c in enumerate(cells):
        m = data["cell"] == i
        assert m.sum() == c.n_ctrl
        obs, act = data["obs"][m], data["actions"][m]
        np.testing.assert_allclose(obs[:, _columns("v_x_cmd")], c.vx_cmd_m_s)
        np.testing.assert_allclose(obs[:, _columns("z_tgt")], c.z_m)
        # the hop starts at its apex: height z_m, at rest vertically
        assert obs[0, _columns("z")][0] == pytest.approx(c.z_m, abs=1e-4)
        u = throttles(c.x, c.n_ctrl, group)
        np.testing.assert_allclose(act, 2.0 * u - 1.0, atol=1e-6)  # the env's throttle = (a + 1) / 2
        # the observation's last throttle is the step before's (the period's last one at the apex)
        np.testing.assert_allclose(obs[1:, _columns("throttle_prev")], u[:-1], atol=1e-6)
        np.testing.assert_allclose(obs[0, _columns("throttle_prev")], u[-1], atol=1e-6)
        np.testing.assert_allclose(data["phase"][m], np.arange(c.n_ctrl) / c.n_ctrl)
        # the hop lands and leaves: stance and flight both in the data
        contact = obs[:, _columns("contact")][:, 0]
        assert 0 < contact.sum() < len(contact)


def test_the_clone_imitates_the_hops_and_loads_as_a_training_start(data, tmp_path):
    import torch

    from hopnewton.rl.checkpoints import build_runner, load_checkpoint
    from studies.bc.floor_bc import HOP_IN_PLACE, clone

    runner, mse = clone(data, epochs=1000, std=0.3, log=None)
    actor = runner.alg.actor
    obs = torch.as_tensor(data["obs"], dtype=torch.float32)
    with torch.no_grad():
        pred = actor.mlp(actor.obs_normalizer(obs)).numpy()
    # far below the error of the best constant action (the data's mean)
    baseline = float(np.mean((data["actions"] - data["actions"].mean(axis=0)) ** 2))
    assert mse == pytest.approx(float(np.mean((pred - data["actions"]) ** 2)), rel=0.2)
    assert mse < 0.1 * baseline
    np.testing.assert_allclose(actor.distribution.log_std_param.detach().numpy(), np.log(0.3), atol=1e-6)
    # the critic and the observation normalizer are hop_in_place's: the planar data never vary roll, yaw or v_y, so
    # a normalizer of the data's statistics would scale those inputs by 1 / eps
    start = torch.load(HOP_IN_PLACE, map_location="cpu", weights_only=False)
    for k, v in runner.alg.critic.state_dict().items():
        torch.testing.assert_close(v, start["critic_state_dict"][k])
    for k, v in actor.obs_normalizer.state_dict().items():
        torch.testing.assert_close(v, start["actor_state_dict"][f"obs_normalizer.{k}"])
    planar = data["obs"].std(axis=0) < 1e-6
    assert planar.sum() >= 3  # the data's constant columns (the commands are constant per cell, not over both)
    assert (actor.obs_normalizer.std.numpy()[planar] > 0.05).all()
    # what --init-from does with it
    path = tmp_path / "bc.pt"
    runner.save(str(path))
    other = build_runner(runner.env, runner.cfg, "cpu")
    load_checkpoint(other, str(path), "cpu", weights_only=True)
    with torch.no_grad():
        again = other.alg.actor.mlp(other.alg.actor.obs_normalizer(obs)).numpy()
    np.testing.assert_allclose(again, pred, atol=1e-6)


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--out", "OUT", "--hops", "0"], "--hops must be in [1, 10], got 0"),
        (["--out", "OUT", "--epochs", "0"], "--epochs must be >= 1, got 0"),
        (["--out", "OUT", "--std", "nan"], "--std must be a positive number, got nan"),
        (["--out", "OUT", "--std", "-1"], "--std must be a positive number, got -1.0"),
        (["--out", "EXISTS"], "exists; pass --overwrite to replace it"),
        (["--out", "OUT", "--start-from", "/nonexistent.pt"], "--start-from /nonexistent.pt: no such file"),
        (["--out", "OUT", "--table", "NOTJSON"], "not a floor table"),
        ([], "the following arguments are required: --out"),
    ],
)
def test_bad_input_is_one_line_and_writes_nothing(argv, message, tmp_path, capsys):
    from studies.bc.floor_bc import main

    (tmp_path / "exists.pt").write_text("keep")
    (tmp_path / "notes.json").write_text("not json")
    swap = {"OUT": str(tmp_path / "new" / "bc.pt"), "EXISTS": str(tmp_path / "exists.pt")}
    swap["NOTJSON"] = str(tmp_path / "notes.json")
    try:
        rc = main([swap.get(a, a) for a in argv])
    except SystemExit as exc:  # the parser's own errors
        rc = exc.code
    err = capsys.readouterr().err
    assert rc == 2
    assert message in err and err.count("\n") == 1, err
    assert not (tmp_path / "new").exists()
    assert (tmp_path / "exists.pt").read_text() == "keep"


def test_the_cli_writes_a_checkpoint_that_evaluation_and_training_take(tmp_path, capsys):
    """``main`` end to end (a few epochs): the checkpoint and the config.json beside it are what ``load_run`` (used by
    scripts/evaluate.py) and ``check_checkpoint`` (scripts/train.py --init-from) accept."""
    from hopnewton.rl.checkpoints import check_checkpoint, load_run
    from studies.bc.floor_bc import main

    out = tmp_path / "bc" / "bc_floor.pt"
    assert main(["--out", str(out), "--epochs", "5"]) == 0
    log = capsys.readouterr().out
    assert "14 cells x 1 hops" in log and "cells that fell: none" in log and f"wrote {out}" in log
    ckpt, config, env_cfg = load_run(out)
    assert config["task"] == "hop_forward" and ckpt["infos"]["bc"]["samples"] > 0
    check_checkpoint(str(out))
    assert main(["--out", str(out), "--epochs", "5"]) == 2  # refused: it exists
