"""scripts/evaluate.py on the CPU: metrics of a synthetic hop train, baselines end to end, checkpoints, bad input."""

import json
import math
from pathlib import Path

import numpy as np
import pytest

from hopnewton import evaluate as ev
from hopnewton.motor import MotorConfig, motor_power, motor_power_from_omega

G = 9.81
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
ALWAYS_DEFINED = (
    "mean_power_w",
    "stance_fraction",
    "vx_mean",
    "vx_rms_error",
    "z_mean",
    "z_rms_error",
    "hop_count",
    "hop_frequency_hz",
    "falls",
    "energy_j",
    "energy_steady_j",
    "distance_m",
)


# --------------------------------------------------------------------------------------- synthetic rollout


def _synthetic(duration=10.0, dt=0.01, period=0.5, stance=0.1, vx=1.0, vx_cmd=1.2, fall_at=None):
    """One env hopping with an exact ballistic flight: apex 0.13 + g (flight/2)^2 / 2, 2 W flight, 10 W stance."""
    k = int(round(duration / dt))
    t = np.arange(k + 1) * dt
    phase = np.mod(t + 1e-9, period)
    contact = (phase < stance - 1e-9).astype(np.int32)  # stance at the start of each period
    tau = phase - stance
    v0 = G * (period - stance) / 2
    z = np.where(contact == 1, 0.13, 0.13 + v0 * tau - G * tau**2 / 2)
    vz = np.where(contact == 1, 0.0, v0 - G * tau)
    touchdown = ((contact[1:] == 1) & (contact[:-1] == 0)).astype(np.int32)
    liftoff = ((contact[1:] == 0) & (contact[:-1] == 1)).astype(np.int32)
    done = np.zeros(k, bool)
    terminated = np.zeros(k, np.int32)
    if fall_at is not None:
        done[fall_at] = True
        terminated[fall_at] = 1
    stance_step = (contact[1:] != 0) | (touchdown != 0) | (liftoff != 0)
    p_rotor = np.where(stance_step, 2.5, 0.5)
    pos = np.zeros((k + 1, 1, 3))
    pos[:, 0, 0] = vx * t
    pos[:, 0, 2] = z
    vel = np.zeros((k + 1, 1, 3))
    vel[:, 0, 0] = vx
    vel[:, 0, 2] = vz
    quat = np.zeros((k + 1, 1, 4))
    quat[..., 3] = 1.0
    steps4 = np.repeat(p_rotor[:, None, None], 4, axis=2)
    traj = ev.Trajectory(
        dt=dt,
        pos_w=pos,
        quat_w=quat,
        lin_vel_w=vel,
        ang_vel_w=np.zeros_like(vel),
        ang_vel_b=np.zeros_like(vel),
        leg_q=np.zeros((k + 1, 1)),
        foot_height=np.zeros((k + 1, 1)),
        contact=contact[:, None],
        v_x_cmd=np.full((k + 1, 1), vx_cmd),
        z_tgt=np.full((k + 1, 1), 0.4),
        throttle=np.zeros((k, 1, 4)),
        thrust_n=np.zeros((k, 1, 4)),
        p_elec_w=steps4,
        p_mech_w=0.5 * steps4,
        omega_rad_s=np.full((k, 1, 4), 2000.0),
        touchdown=touchdown[:, None],
        liftoff=liftoff[:, None],
        done=done[:, None],
        terminated=terminated[:, None],
        mass_kg=np.array([0.099]),
        mass_scale=np.ones(1),
        contact_dampratio=np.ones(1),
    )
    apex = 0.13 + v0**2 / (2 * G)
    return traj, apex, stance_step


def test_metrics_of_a_synthetic_hop_train():
    traj, apex, stance_step = _synthetic()
    m = ev.env_metrics(traj, 0, 0.3)
    steady = traj.t[1:] > 3.0 + 1e-9
    assert m["mean_power_flight_w"] == pytest.approx(2.0)
    assert m["mean_power_stance_w"] == pytest.approx(10.0)
    frac = stance_step[steady].mean()
    assert m["stance_fraction"] == pytest.approx(frac)
    assert m["mean_power_w"] == pytest.approx(10.0 * frac + 2.0 * (1 - frac))
    assert m["apex_heights"] and np.allclose(m["apex_heights"], apex, atol=1e-6)
    assert m["apex_height_mean"] == pytest.approx(apex, abs=1e-6)
    assert m["apex_height_error"] == pytest.approx(abs(apex - 0.4), abs=1e-6)
    assert m["apex_height_offset"] == pytest.approx(apex - 0.4, abs=1e-6)
    assert m["hop_frequency_hz"] == pytest.approx(2.0, abs=0.15)
    assert np.allclose(np.diff(m["touchdown_times"]), 0.5) and np.allclose(np.diff(m["liftoff_times"]), 0.5)
    assert m["vx_mean"] == pytest.approx(1.0) and m["vx_rms_error"] == pytest.approx(0.2)
    assert m["distance_m"] == pytest.approx(7.0, abs=0.011)
    assert m["energy_steady_j"] == pytest.approx(m["mean_power_w"] * 7.0, rel=1e-9)
    assert m["cost_of_transport"] == pytest.approx(m["energy_steady_j"] / (0.099 * G * m["distance_m"]))
    assert m["falls"] == 0 and m["fall_times"] == []
    cycles = ev.hop_cycles(traj, [0], 3.0)
    assert cycles.shape == (14, ev.PHASE_POINTS, 2) and np.allclose(cycles, 0.0)


def test_a_reset_drops_the_hop_it_interrupts_and_counts_a_fall():
    traj, _, _ = _synthetic()
    n_apex = len(ev.find_apexes(traj, 0)[0])
    traj, _, _ = _synthetic(fall_at=520)  # mid-flight of the hop that lifts off at 5.1 s
    m = ev.env_metrics(traj, 0, 0.3)
    assert m["falls"] == 1 and m["fall_times"] == [5.21]
    assert len(m["apex_heights"]) == n_apex - 1


def test_summary_is_mean_with_student_t_interval():
    s = ev.summarize([1.0, 2.0, 3.0, None])
    assert s["n"] == 3 and s["mean"] == pytest.approx(2.0) and s["std"] == pytest.approx(1.0)
    assert s["ci95"] == pytest.approx([2.0 - 4.303 / math.sqrt(3), 2.0 + 4.303 / math.sqrt(3)])
    assert s["per_env"] == [1.0, 2.0, 3.0, None]
    assert ev.summarize([None])["mean"] is None and ev.t975(100) == 1.96


def test_restitution_mapping_is_the_linear_contact_relation():
    assert ev.restitution_to_dampratio(0.0) == 1.0
    for e in (0.05, 0.3, 0.7, 0.95):
        zeta = ev.restitution_to_dampratio(e)
        assert 0 < zeta < 1
        assert math.exp(-zeta * math.pi / math.sqrt(1 - zeta**2)) == pytest.approx(e)
        assert ev.dampratio_to_restitution(zeta) == pytest.approx(e)
    with pytest.raises(ValueError):
        ev.restitution_to_dampratio(1.0)


def test_efficiency_map_matches_the_motor_model_on_the_load_curve():
    cfg = MotorConfig()
    w = np.linspace(100.0, cfg.omega_max, 50)
    assert np.allclose(ev.efficiency_map(w, cfg.k_m * w**2, cfg), motor_power_from_omega(w, cfg)["efficiency"])
    # Off the curve: zero load does no work; more load at a given speed moves along eq. (2)-(3).
    assert np.all(ev.efficiency_map(w, 0.0, cfg) == 0.0)


def test_euler_pitch_of_a_rotation_about_y():
    angle = 0.3
    q = np.array([0.0, math.sin(angle / 2), 0.0, math.cos(angle / 2)])
    roll, pitch, yaw = ev.euler_zyx(q)
    assert pitch == pytest.approx(angle) and roll == pytest.approx(0.0) and yaw == pytest.approx(0.0)


# ------------------------------------------------------------------------------------- baselines end to end


@pytest.fixture(scope="module")
def zero_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("eval_zero")
    argv = ["--policy", "zero", "--num-envs", "2", "--duration", "1.5"]
    assert ev.main([*argv, "--out", str(out), "--no-progress"]) == 0
    return out


@pytest.fixture(scope="module")
def hover_run(tmp_path_factory):
    """The hover baseline as a 2-speed sweep (1 trial each): exercises --sweep and its figure too."""
    out = tmp_path_factory.mktemp("eval_hover")
    argv = ["--policy", "hover", "--sweep", "--sweep-speeds", "0.5", "1.5", "--trials", "1", "--duration", "2"]
    assert ev.main([*argv, "--z", "0.4", "--out", str(out), "--no-progress"]) == 0
    return out


def _metrics(out: Path) -> dict:
    return json.loads((out / "metrics.json").read_text())


@pytest.mark.parametrize("run", ["zero_run", "hover_run"])
def test_metrics_have_the_documented_keys_and_every_figure(run, request):
    out = request.getfixturevalue(run)
    m = _metrics(out)
    for key in ev.SCALAR_METRICS:
        s = m[key]
        assert set(s) == {"mean", "ci95", "std", "n", "per_env"} and len(s["per_env"]) == 2, key
        for v in [s["mean"], *s["ci95"], *s["per_env"]]:
            assert v is None or math.isfinite(v), key
    for key in ALWAYS_DEFINED:
        assert m[key]["n"] == 2 and all(math.isfinite(v) for v in m[key]["per_env"]), key
    for key in ev.EVENT_LISTS:
        assert len(m[key]) == 2 and all(isinstance(x, list) for x in m[key]), key
    documented = (Path(__file__).resolve().parent.parent / "docs" / "EVALUATION.md").read_text()
    for key in m:
        assert f"`{key}`" in documented, f"metrics.json key {key} is not in docs/EVALUATION.md"
    figures = [ev.FIGURES[k] for k in ("kinematics", "vertical_phase", "power", "efficiency_map", "pitch_phase")]
    if run == "hover_run":
        figures.append(ev.FIGURES["tracking"])
    assert sorted(m["figures"]) == sorted(figures)
    for name in figures:
        assert (out / name).read_bytes()[:8] == PNG_MAGIC, name
    traj = ev.Trajectory.load(out / "trajectory.npz")
    assert traj.num_envs == 2 and traj.pos_w.shape[0] == traj.num_steps + 1


def test_hover_holds_altitude_and_draws_hover_power(hover_run):
    m = _metrics(hover_run)
    assert m["sweep"].keys() == {"0.5", "1.5"}
    assert m["falls"]["per_env"] == [0, 0]
    assert m["stance_fraction"]["per_env"] == [0.0, 0.0]  # it flies: the foot never touches
    for i in range(2):
        assert m["z_rms_error"]["per_env"][i] < 0.03
        assert abs(m["z_mean"]["per_env"][i] - 0.4) < 0.02
    assert m["apex_height_mean"]["mean"] is None  # no flight phase starts with a liftoff
    hover_w = 4 * float(motor_power(0.099 * G / 4)["p_elec"])  # 18.58 W, the paper's hovering baseline
    for p in m["mean_power_w"]["per_env"]:
        assert p == pytest.approx(hover_w, rel=0.05)
    # It does fly forward: past the transient the speed is near each env's command.
    assert m["sweep"]["0.5"]["vx_mean"]["mean"] == pytest.approx(0.5, abs=0.2)
    assert m["sweep"]["1.5"]["vx_mean"]["mean"] > 0.8


def test_zero_policy_is_passive(zero_run):
    m = _metrics(zero_run)
    assert all(p < 0.05 for p in m["mean_power_w"]["per_env"])  # only the motors' static current
    assert all(len(td) >= 1 for td in m["touchdown_times"])  # it drops onto its leg


def test_compare_writes_the_table_and_figures(zero_run, hover_run, tmp_path, capsys):
    out = tmp_path / "cmp"
    assert ev.main(["--compare", str(hover_run), str(zero_run / "metrics.json"), "--out", str(out)]) == 0
    table = (out / "comparison.md").read_text()
    rows = [line for line in table.splitlines() if line.startswith("| hover") or line.startswith("| zero")]
    assert len(rows) == 2 and "(reference)" in rows[0]
    for name in ("power_comparison", "pitch_phase_comparison"):
        assert (out / ev.FIGURES[name]).read_bytes()[:8] == PNG_MAGIC
    assert "reduction by hover" in capsys.readouterr().out


# ---------------------------------------------------------------------------------------------- checkpoints


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    """An untrained rsl-rl checkpoint + its TorchScript export, as scripts/train.py lays them out."""
    import contextlib
    import io

    import torch
    from rsl_rl.runners import OnPolicyRunner

    import tasks
    from hopnewton.config import to_jsonable
    from hopnewton.env import HopEnv
    from hopnewton.train import export_policy

    run = tmp_path_factory.mktemp("run")
    env_cfg, ppo = tasks.load("hop_forward")
    env_cfg.num_envs = 2
    env = HopEnv(env_cfg)
    torch.manual_seed(3)
    with contextlib.redirect_stdout(io.StringIO()):
        runner = OnPolicyRunner(env, ppo, None, device="cpu")
    runner.save(str(run / "model_0.pt"))
    export_policy(runner, run / "exported", "hop_forward", env_cfg)
    (run / "config.json").write_text(json.dumps({"task": "hop_forward", "env": to_jsonable(env_cfg), "ppo": ppo}))
    return run, env


def test_rebuilt_checkpoint_and_exported_policy_agree(checkpoint):
    import torch

    run, env = checkpoint
    a = ev.resolve_policy(str(run / "model_0.pt"))
    b = ev.resolve_policy(str(run / "exported" / "policy.pt"))
    assert (a.kind, b.kind) == ("checkpoint", "torchscript") and a.task == b.task == "hop_forward"
    assert a.vx_range == b.vx_range == (0.0, 2.0) and ev.resolve_policy(str(run)).path == run / "model_0.pt"
    obs = torch.randn(2, 18)
    u_a = ev.make_policy(a, env).act(obs)
    u_b = ev.make_policy(b, env).act(obs)
    assert u_a.shape == (2, 4) and torch.allclose(u_a, u_b, atol=1e-6)
    assert torch.all((u_a >= 0) & (u_a <= 1))


def test_checkpoint_end_to_end(checkpoint, tmp_path):
    run, _ = checkpoint
    out = tmp_path / "ck"
    argv = ["--checkpoint", str(run / "model_0.pt"), "--num-envs", "2", "--duration", "0.5", "--no-figures"]
    assert ev.main([*argv, "--vx", "1.0", "--mass-scale", "1.1", "--restitution", "0.3", "--out", str(out)]) == 0
    m = _metrics(out)
    assert m["policy"]["kind"] == "checkpoint" and m["command"] == {"vx": 1.0, "z": 0.4}
    assert m["settings"]["mass_scale"] == pytest.approx([1.1, 1.1])
    assert m["settings"]["contact_dampratio"] == pytest.approx([ev.restitution_to_dampratio(0.3)] * 2, rel=1e-6)
    assert m["settings"]["restitution_nominal"] == pytest.approx([0.3, 0.3], rel=1e-5)
    assert math.isfinite(m["mean_power_w"]["mean"])


# ---------------------------------------------------------------------------------------------- bad input


def _fake_checkpoint(directory: Path, obs_dim: int = 18, task: str | None = "hop_forward") -> Path:
    import torch

    directory.mkdir(parents=True, exist_ok=True)
    path = directory / "model_5.pt"
    torch.save({"actor_state_dict": {"mlp.0.weight": torch.zeros(8, obs_dim)}}, path)
    if task is not None:
        (directory / "config.json").write_text(json.dumps({"task": task}))
    return path


def _fails(argv, capsys, expected: str) -> None:
    assert ev.main([*argv, "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ") and expected in err, err
    assert len(err.splitlines()) == 1 and "Traceback" not in err


def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys):
    _fails(["--checkpoint", str(tmp_path / "nope.pt")], capsys, "checkpoint not found")
    garbage = tmp_path / "garbage.pt"
    garbage.write_bytes(b"not a checkpoint")
    _fails(["--checkpoint", str(garbage)], capsys, "cannot read checkpoint")
    _fails(["--checkpoint", str(_fake_checkpoint(tmp_path / "a", obs_dim=20))], capsys, "expects 20 observations")
    ck = _fake_checkpoint(tmp_path / "b", task="hop_in_place")
    _fails(["--checkpoint", str(ck), "--task", "hop_forward"], capsys, "trained on task 'hop_in_place'")
    _fails(["--checkpoint", str(ck), "--vx", "1.0"], capsys, "outside the range")
    ck = _fake_checkpoint(tmp_path / "c")
    _fails(["--checkpoint", str(ck), "--vx", "3"], capsys, "[0, 2]")
    _fails(["--checkpoint", str(ck), "--z", "0.9"], capsys, "--z 0.9 is outside")
    _fails(["--checkpoint", str(_fake_checkpoint(tmp_path / "d", task="hop_sideways"))], capsys, "unknown task")
    _fails(["--checkpoint", str(_fake_checkpoint(tmp_path / "e", task=None))], capsys, "pass --task")
    _fails(["--policy", "hover", "--restitution", "1.5"], capsys, "--restitution must be in [0, 1)")
    _fails(["--policy", "hover", "--duration", "0"], capsys, "--duration must be positive")
    _fails(["--policy", "hover", "--task", "hop_sideways"], capsys, "unknown task")
    _fails(["--compare", str(tmp_path / "nope.pt")], capsys, "checkpoint not found")


def test_env_config_comes_from_the_run_with_this_checkouts_asset():
    import tasks
    from hopnewton import DEFAULT_ASSET
    from hopnewton.config import to_jsonable

    cfg, _ = tasks.load("hop_forward")
    run_env = to_jsonable(cfg)
    run_env["sim"]["asset"] = "/gpu-host/checkout/usd/hopper.usda"
    run_env["motor"]["tau_s"] = 0.03  # a physics override of the training run is kept
    source = ev.PolicySource("checkpoint", "x", "hop_forward", None, (0.0, 2.0), (0.35, 0.65), {"env": run_env})
    out = ev.build_env_config(source, ev.EvalArgs(policy="hover", duration_s=3.0), 4, (1.0, 1.0), 0.5)
    assert out.sim.asset == DEFAULT_ASSET and out.motor.tau_s == 0.03
    assert (out.num_envs, out.vx_cmd_range, out.z_tgt_range) == (4, (1.0, 1.0), (0.5, 0.5))
    assert not out.randomization.enabled and out.init_vx_fraction == (0.0, 0.0) and out.episode_length_s > 3.0
