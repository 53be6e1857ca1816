"""scripts/train.py end to end on the CPU: checkpoint, resume, export, determinism, bad input."""

import json
from pathlib import Path

import pytest
import torch

from hopnewton.train import main


def _run(tmp_path: Path, *extra: str) -> Path:
    root = tmp_path / "logs"
    before = set(root.glob("hop_forward/*")) if root.exists() else set()
    args = ["--task", "hop_forward", "--num-envs", "8", "--max-iterations", "2", "--device", "cpu"]
    assert main([*args, "--log-root", str(root), *extra]) == 0
    (run,) = set(root.glob("hop_forward/*")) - before
    return run


def _first_losses(run: Path) -> dict[str, float]:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(run))
    acc.Reload()
    return {tag: acc.Scalars(tag)[0].value for tag in acc.Tags()["scalars"] if tag.startswith("Loss/")}


@pytest.fixture(scope="module")
def first_run(tmp_path_factory):
    return _run(tmp_path_factory.mktemp("train"), "--seed", "7", "--run-name", "a")


def test_run_writes_checkpoint_config_and_export(first_run):
    assert (first_run / "model_1.pt").is_file()
    cfg = json.loads((first_run / "config.json").read_text())
    assert cfg["task"] == "hop_forward" and cfg["env"]["num_envs"] == 8 and "algorithm" in cfg["ppo"]
    assert (first_run / "exported" / "policy.pt").is_file() and (first_run / "exported" / "policy.onnx").is_file()


def test_exported_policy_equals_live_policy(first_run):
    from rsl_rl.runners import OnPolicyRunner

    import tasks
    from hopnewton.env import HopEnv
    from hopnewton.policy import actions_to_throttle

    env_cfg, ppo_cfg = tasks.load("hop_forward")
    env_cfg.num_envs = 8
    env = HopEnv(env_cfg)
    runner = OnPolicyRunner(env, ppo_cfg, None, device="cpu")
    runner.load(str(first_run / "model_1.pt"))
    live = runner.get_inference_policy("cpu")
    obs = env.get_observations()
    exported = torch.jit.load(str(first_run / "exported" / "policy.pt"))
    with torch.no_grad():
        expected = actions_to_throttle(live(obs))
        got = exported(obs["policy"])
    torch.testing.assert_close(got, expected)
    assert ((got >= 0) & (got <= 1)).all()


def test_resume_continues_from_checkpoint(first_run, tmp_path):
    run = _run(tmp_path, "--resume", str(first_run / "model_1.pt"))
    assert json.loads((run / "config.json").read_text())["resume"].endswith("model_1.pt")
    # rsl-rl continues the iteration count of the checkpoint (iter 1) instead of restarting at 0.
    final = torch.load(run / "model_2.pt", map_location="cpu", weights_only=False)
    assert final["iter"] == 2
    assert not (run / "model_0.pt").exists()


def test_same_seed_same_first_losses(first_run, tmp_path):
    again = _run(tmp_path, "--seed", "7", "--run-name", "b")
    a, b = _first_losses(first_run), _first_losses(again)
    assert a and a.keys() == b.keys()
    for k in a:
        assert a[k] == pytest.approx(b[k], rel=1e-5, abs=1e-7), k


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--task", "hop_sideways"], "available tasks: hop_forward"),
        (["env.reward.w_bogus=1"], "w_bogus"),
        (["env.reward.w_phase=fast"], "env.reward.w_phase"),
        (["--num-envs", "0"], "--num-envs must be positive"),
        (["--resume", "/nonexistent/model_9.pt"], "checkpoint not found"),
        (["env.sim.asset=/nonexistent/hopper.usda"], "hopper USD not found"),
    ],
)
def test_bad_input_is_one_clear_line(tmp_path, capsys, args, message):
    root = tmp_path / "logs"
    assert main(["--device", "cpu", "--log-root", str(root), *args]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1 and "Traceback" not in err
    assert not root.exists()


def test_corrupt_checkpoint(tmp_path, capsys):
    bad = tmp_path / "model_1.pt"
    bad.write_bytes(b"not a checkpoint")
    assert main(["--device", "cpu", "--log-root", str(tmp_path / "logs"), "--resume", str(bad)]) == 2
    assert "cannot read checkpoint" in capsys.readouterr().err
    assert bad.read_bytes() == b"not a checkpoint"


def test_overrides_reach_nested_and_frozen_configs():
    import tasks
    from hopnewton.config import OverrideError, apply_override

    env_cfg, ppo_cfg = tasks.load("hop_forward")
    root = {"env": env_cfg, "ppo": ppo_cfg}
    for item in (
        "env.reward.manifold_spring_energy=True",
        "env.reward.w_eff=1",
        "env.motor.tau_s=0.03",
        "env.vx_cmd_range=(0.5,1.5)",
        "ppo.algorithm.schedule=fixed",
    ):
        apply_override(root, item)
    env_cfg = root["env"]
    assert env_cfg.reward.manifold_spring_energy is True and env_cfg.reward.w_eff == 1.0
    assert env_cfg.motor.tau_s == 0.03 and env_cfg.vx_cmd_range == (0.5, 1.5)
    assert root["ppo"]["algorithm"]["schedule"] == "fixed"
    with pytest.raises(OverrideError, match="tau_s"):
        apply_override(root, "env.motor.tau_s=-1.0")  # MotorConfig validation names the field
    with pytest.raises(OverrideError, match="num_envs"):
        apply_override(root, "env.num_envs=True")


def test_overrides_may_sit_between_options():
    from hopnewton.train import parse_args

    args = parse_args(["--num-envs", "8", "ppo.save_interval=5", "--run-name", "x", "env.reward.w_eff=0.3"])
    assert args.overrides == ["ppo.save_interval=5", "env.reward.w_eff=0.3"] and args.run_name == "x"


def test_torchrun_rank_picks_its_gpu_and_seed(monkeypatch):
    """Under torchrun each rank builds its env on cuda:LOCAL_RANK with seed + RANK (no GPU needed to check)."""
    from hopnewton.train import build_configs, parse_args

    monkeypatch.setenv("WORLD_SIZE", "2")
    monkeypatch.setenv("LOCAL_RANK", "1")
    monkeypatch.setenv("RANK", "1")
    env_cfg, ppo_cfg = build_configs(parse_args(["--seed", "5", "--num-envs", "16"]))
    assert env_cfg.device == "cuda:1" and env_cfg.seed == 6 and ppo_cfg["seed"] == 6


def test_export_checkpoint_matches_end_of_run_export(first_run, tmp_path):
    from hopnewton.train import export_checkpoint

    paths = export_checkpoint(first_run / "model_1.pt", tmp_path / "exp")
    obs = torch.randn(5, 18)
    a = torch.jit.load(str(paths["jit"]))(obs)
    b = torch.jit.load(str(first_run / "exported" / "policy.pt"))(obs)
    torch.testing.assert_close(a, b)
    assert paths["onnx"].is_file()
