"""scripts/train.py end to end on the CPU: checkpoint, resume, export, determinism, bad input."""

import csv
import json
from pathlib import Path

import pytest
import torch

from hopnewton.apps.train import main


def _run(tmp_path: Path, *extra: str) -> Path:
    root = tmp_path / "logs"
    before = set(root.glob("hop_forward/*")) if root.exists() else set()
    args = ["--task", "hop_forward", "--num-envs", "8", "--max-iterations", "2", "--device", "cpu", "--no-final-eval"]
    args.append("--from-scratch")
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
    from hopnewton.env.env import HopEnv
    from hopnewton.rl.export import actions_to_throttle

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


def test_resume_continues_the_training_to_its_budget(first_run, tmp_path, capsys):
    run = _run(
        tmp_path, "--seed", "7", "--run-name", "a", "--max-iterations", "4", "--resume", str(first_run / "model_1.pt")
    )
    assert json.loads((run / "config.json").read_text())["resume"].endswith("model_1.pt")
    # the checkpoint finished iterations 0 and 1 of a training of 4: the resumed run does 2 and 3, numbered as such
    assert sorted(p.name for p in run.glob("model_*.pt")) == ["model_3.pt"]
    final = torch.load(run / "model_3.pt", map_location="cpu", weights_only=False)
    assert final["iter"] == 3
    out = capsys.readouterr().out
    assert "it     3/4 |" in out and "it     4/4 |" in out
    # the record and the history are the whole training's: both parts, one wall-clock and env-step axis
    first, whole = (json.loads((d / "record.json").read_text()) for d in (first_run, run))
    assert whole["iterations"] == 4 and whole["env_steps"] == 4 * 8 * 24 and whole["start_iteration"] == 0
    assert [p["iterations"] for p in whole["parts"]] == [2, 2] and whole["command"] == first["command"]
    assert "--resume" in whole["parts"][1]["command"]
    assert whole["wall_clock_s"] == pytest.approx(first["wall_clock_s"] + whole["parts"][1]["wall_clock_s"], abs=0.2)
    with (run / "progress.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert [int(r["iteration"]) for r in rows] == [1, 2, 3, 4]
    assert [int(r["env_steps"]) for r in rows] == [8 * 24 * k for k in (1, 2, 3, 4)]
    walls = [float(r["wall_s"]) for r in rows]
    assert walls == sorted(walls)


def test_resume_with_another_config_or_nothing_left_is_one_line(first_run, tmp_path, capsys):
    ckpt = str(first_run / "model_1.pt")
    root = tmp_path / "logs"
    base = ["--device", "cpu", "--num-envs", "8", "--seed", "7", "--log-root", str(root), "--resume", ckpt]
    assert main([*base, "--max-iterations", "4", "env.reward.w_phase=0.5"]) == 2
    err = capsys.readouterr().err.strip()
    assert "env.reward.w_phase is" in err and "--init-from" in err and len(err.splitlines()) == 1
    assert main([*base, "--max-iterations", "2"]) == 2
    assert "nothing left to continue" in capsys.readouterr().err
    assert not root.exists()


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
        (["env.reward.w_eff=1"], "'w_eff' is now called 'w_waste'"),
        (["env.reward.w_phase=fast"], "env.reward.w_phase"),
        (["--num-envs", "0"], "--num-envs must be positive"),
        (["--resume", "/nonexistent/model_9.pt"], "checkpoint not found"),
        (["env.sim.asset=/nonexistent/hopper.usda"], "hopper USD not found"),
        (["--seed", "-1"], "--seed must be in [0, 2^31)"),
        (["--device", "tpu"], "unknown device 'tpu'"),
        (["--time-limit-s", "nan"], "--time-limit-s must be a positive finite"),
        (["ppo.algorithm.learning_rate=-1e-3"], "ppo.algorithm.learning_rate must be a finite number in (0.0, inf)"),
        (["ppo.num_steps_per_env=0"], "ppo.num_steps_per_env must be"),
        (["ppo.algorithm.gamma=1.5"], "ppo.algorithm.gamma"),
        (["ppo.algorithm.num_mini_batches=100000"], "exceeds the batch"),
        (["ppo.actor.distribution_cfg.init_std=0.0"], "init_std"),
        (["env.episode_length_s=inf"], "episode_length_s"),
        (["env.sim.physics_dt_s=inf"], "physics_dt_s"),
        (["env.vx_cmd_range=(0.0,inf)"], "vx_cmd_range"),
        (["--run-name", "a/b"], "--run-name must be a plain folder-name suffix"),
        (["--num-envs", "2147483648"], "--num-envs must be an integer in [1, 2^31 - 1]"),
        (["--num-envs", "1000000000"], "--num-envs 1000000000 needs about"),
    ],
)
def test_bad_input_is_one_clear_line(tmp_path, capsys, args, message):
    root = tmp_path / "logs"
    assert main(["--device", "cpu", "--log-root", str(root), *args]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1 and "Traceback" not in err
    assert not root.exists()


def test_cuda_device_without_a_gpu_is_one_line(tmp_path, capsys):
    if torch.cuda.is_available():
        pytest.skip("this machine has a GPU")
    root = tmp_path / "logs"
    assert main(["--device", "cuda:0", "--log-root", str(root)]) == 2
    err = capsys.readouterr().err.strip()
    assert "device cuda:0 is not available here" in err and len(err.splitlines()) == 1
    assert not root.exists()


def test_log_root_that_cannot_be_made(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("a file, not a directory")
    assert main(["--device", "cpu", "--log-root", str(blocker / "logs")]) == 2
    assert "cannot make the log directory" in capsys.readouterr().err
    assert blocker.read_text() == "a file, not a directory"


def test_runs_started_in_the_same_second_get_their_own_directories(tmp_path):
    from hopnewton.rl.train_args import make_log_dir

    dirs = {make_log_dir(tmp_path, "hop_forward", "run") for _ in range(3)}
    assert len(dirs) == 3 and all(d.is_dir() for d in dirs)


def test_resume_of_another_shape_is_refused_before_anything_is_written(tmp_path, capsys):
    small = _run(tmp_path / "a", "ppo.actor.hidden_dims=[16,16]", "ppo.critic.hidden_dims=[16,16]")
    root = tmp_path / "b"
    args = ["--device", "cpu", "--num-envs", "8", "--log-root", str(root), "--resume", str(small / "model_1.pt")]
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert "does not fit this task's networks" in err and len(err.splitlines()) == 1
    assert not root.exists()


def test_asset_is_stored_relative_to_the_project(first_run):
    assert json.loads((first_run / "config.json").read_text())["env"]["sim"]["asset"] == "usd/hopper.usda"


def test_cpu_default_starts_from_the_committed_hopping_policy(tmp_path, capsys):
    """On a CPU, hop_forward starts from the committed hop_in_place actor and critic (issue 18), says so, and
    records it; --from-scratch and --resume turn it off."""
    from rsl_rl.runners import OnPolicyRunner

    import tasks
    from hopnewton import REPO_ROOT
    from hopnewton.apps.train import parse_args
    from hopnewton.env.env import HopEnv
    from hopnewton.rl.train_args import default_init

    run = _run(tmp_path, "--max-iterations", "1")  # _run passes --from-scratch
    assert json.loads((run / "config.json").read_text())["init_from"] is None
    root = tmp_path / "logs_default"
    args = ["--task", "hop_forward", "--num-envs", "8", "--max-iterations", "1", "--device", "cpu"]
    assert main([*args, "--no-final-eval", "--log-root", str(root)]) == 0
    (default_run,) = root.glob("hop_forward/*")
    committed = json.loads((default_run / "config.json").read_text())["init_from"]
    assert committed.startswith("models/hop_in_place/model_") and committed.endswith(".pt")
    assert "starting from the committed policy models/hop_in_place/" in capsys.readouterr().out
    # the run's first checkpoint carries the committed weights after one update, not random ones
    env_cfg, ppo_cfg = tasks.load("hop_forward")
    env_cfg.num_envs = 8
    runner = OnPolicyRunner(HopEnv(env_cfg), ppo_cfg, None, device="cpu")
    runner.load(str(default_run / "model_0.pt"))
    start = torch.load(REPO_ROOT / committed, map_location="cpu", weights_only=False)["actor_state_dict"]
    got = runner.alg.get_policy().state_dict()
    key = next(k for k in start if k.endswith("weight"))
    assert torch.allclose(got[key], start[key], atol=0.05)  # one small PPO step away
    assert default_init(parse_args(["--task", "hop_forward", "--from-scratch"]), "cpu") is None
    assert default_init(parse_args(["--task", "hop_forward"]), "cuda:0") is None
    assert default_init(parse_args(["--task", "hop_forward_naive"]), "cpu") is None


def test_end_of_run_summary_names_its_evaluation(tmp_path, capsys):
    """Every run ends with a short evaluation of its final policy and one summary line (issue 18)."""
    root = tmp_path / "logs"
    args = ["--task", "hop_forward", "--num-envs", "4", "--max-iterations", "1", "--device", "cpu", "--from-scratch"]
    assert main([*args, "--log-root", str(root)]) == 0
    out = capsys.readouterr().out
    (line,) = [x for x in out.splitlines() if x.startswith("[hopnewton] final policy")]
    assert "4 envs x 5 s at v_x,cmd 1 m/s, z_tgt 0.4 m" in line
    assert "python scripts/evaluate.py --checkpoint" in out and "python scripts/export_usd.py" in out
    (run,) = root.glob("hop_forward/*")
    m = json.loads((run / "final_eval" / "metrics.json").read_text())
    assert m["settings"]["num_envs"] == 4 and m["command"] == {"vx": 1.0, "z": 0.4}
    # the line reports what the evaluation measured, and its verdict follows from it
    assert f"power {m['mean_power_w']['mean']:.2f} W" in line
    falls = int(sum(m["falls"]["per_env"]))
    assert f"falls {falls}" in line
    hops = (m["hop_frequency_hz"]["mean"] or 0.0) >= 1.0 and falls == 0
    assert line.endswith("it hops") if hops else "it does NOT hop" in line


def test_corrupt_checkpoint(tmp_path, capsys):
    bad = tmp_path / "model_1.pt"
    bad.write_bytes(b"not a checkpoint")
    assert main(["--device", "cpu", "--log-root", str(tmp_path / "logs"), "--resume", str(bad)]) == 2
    assert "cannot read checkpoint" in capsys.readouterr().err
    assert bad.read_bytes() == b"not a checkpoint"


def test_overrides_reach_nested_and_frozen_configs():
    import tasks
    from hopnewton.util.config_tree import OverrideError, apply_override

    env_cfg, ppo_cfg = tasks.load("hop_forward")
    root = {"env": env_cfg, "ppo": ppo_cfg}
    for item in (
        "env.reward.manifold_spring_energy=True",
        "env.reward.w_waste=1",
        "env.motor.tau_s=0.03",
        "env.vx_cmd_range=(0.5,1.5)",
        "ppo.algorithm.schedule=fixed",
    ):
        apply_override(root, item)
    env_cfg = root["env"]
    assert env_cfg.reward.manifold_spring_energy is True and env_cfg.reward.w_waste == 1.0
    assert env_cfg.motor.tau_s == 0.03 and env_cfg.vx_cmd_range == (0.5, 1.5)
    assert root["ppo"]["algorithm"]["schedule"] == "fixed"
    with pytest.raises(OverrideError, match="tau_s"):
        apply_override(root, "env.motor.tau_s=-1.0")  # MotorConfig validation names the field
    with pytest.raises(OverrideError, match="num_envs"):
        apply_override(root, "env.num_envs=True")


def test_overrides_may_sit_between_options():
    from hopnewton.apps.train import parse_args

    args = parse_args(["--num-envs", "8", "ppo.save_interval=5", "--run-name", "x", "env.reward.w_waste=0.3"])
    assert args.overrides == ["ppo.save_interval=5", "env.reward.w_waste=0.3"] and args.run_name == "x"


def test_torchrun_rank_picks_its_gpu_and_seed(monkeypatch):
    """Under torchrun each rank builds its env on cuda:LOCAL_RANK with seed + RANK (no GPU needed to check)."""
    from hopnewton.apps.train import parse_args
    from hopnewton.rl.train_args import build_configs

    monkeypatch.setenv("WORLD_SIZE", "2")
    monkeypatch.setenv("LOCAL_RANK", "1")
    monkeypatch.setenv("RANK", "1")
    env_cfg, ppo_cfg = build_configs(parse_args(["--seed", "5", "--num-envs", "16"]))
    assert env_cfg.device == "cuda:1" and env_cfg.seed == 6 and ppo_cfg["seed"] == 6


def test_export_checkpoint_matches_end_of_run_export(first_run, tmp_path):
    from hopnewton.rl.export import export_checkpoint

    paths = export_checkpoint(first_run / "model_1.pt", tmp_path / "exp")
    obs = torch.randn(5, 18)
    a = torch.jit.load(str(paths["jit"]))(obs)
    b = torch.jit.load(str(first_run / "exported" / "policy.pt"))(obs)
    torch.testing.assert_close(a, b)
    assert paths["onnx"].is_file()


def test_cpu_training_takes_the_cores_the_load_leaves():
    """Without OMP_NUM_THREADS a CPU training takes the cores left free by the last minute's load (at least one); with
    it, torch's own choice stands. So two trainings started one after the other on 2 cores take one each."""
    from hopnewton.rl.train import cpu_threads

    def load(x):
        return lambda: (x, x, x)

    assert cpu_threads({}, lambda: 2, load(0.1)) == 2
    assert cpu_threads({}, lambda: 2, load(1.0)) == 1  # another training runs
    assert cpu_threads({}, lambda: 2, load(5.0)) == 1
    assert cpu_threads({}, lambda: 16, load(3.6)) == 12
    assert cpu_threads({}, lambda: None, load(0.0)) == 1
    assert cpu_threads({"OMP_NUM_THREADS": "3"}, lambda: 2, load(0.0)) is None

    def no_loadavg():
        raise OSError("no load average here")

    assert cpu_threads({}, lambda: 4, no_loadavg) == 4
