"""scripts/evaluate.py on the CPU: metrics of a synthetic hop train, baselines end to end (single run, --sweep,
--grid, --step), checkpoints, bad input."""

import json
import math
from pathlib import Path

import numpy as np
import pytest

from hopnewton.apps.evaluate import main
from hopnewton.env.metric_names import SCALAR_METRICS
from hopnewton.eval import grid as eg
from hopnewton.eval.figures import FIGURES, PHASE_POINTS, efficiency_map, hop_cycles
from hopnewton.eval.metrics import EVENT_LISTS, env_metrics, find_apexes, summarize, t975
from hopnewton.eval.policies import PolicySource, make_policy, resolve_policy
from hopnewton.eval.rollout import Trajectory, build_env_config, dampratio_to_restitution, restitution_to_dampratio
from hopnewton.eval.settings import EvalArgs, EvalError, check_args
from hopnewton.physics.motor import MotorConfig, motor_power, motor_power_from_omega
from hopnewton.physics.rotations import euler_zyx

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


def _synthetic(duration=10.0, dt=0.01, period=0.5, stance=0.1, vx=1.0, vx_cmd=1.2, fall_at=None, vy=0.0, yaw_rate=0.0):
    """One env hopping with an exact ballistic flight: apex 0.13 + g (flight/2)^2 / 2, 2 W flight, 10 W stance.

    ``vy`` [m/s] drifts it sideways, ``yaw_rate`` [rad/s] turns its heading (yaw = yaw_rate t).
    """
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
    pos[:, 0, 1] = vy * t
    pos[:, 0, 2] = z
    vel = np.zeros((k + 1, 1, 3))
    vel[:, 0, 0] = vx
    vel[:, 0, 2] = vz
    quat = np.zeros((k + 1, 1, 4))
    quat[:, 0, 2] = np.sin(yaw_rate * t / 2)
    quat[:, 0, 3] = np.cos(yaw_rate * t / 2)
    steps4 = np.repeat(p_rotor[:, None, None], 4, axis=2)
    traj = Trajectory(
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
    m = env_metrics(traj, 0, 0.3)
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
    assert m["lateral_drift_m"] == 0.0 and m["drift_per_5m"] == 0.0 and m["heading_change_rad"] == 0.0
    cycles = hop_cycles(traj, [0], 3.0)
    assert cycles.shape == (14, PHASE_POINTS, 2) and np.allclose(cycles, 0.0)


def test_a_reset_drops_the_hop_it_interrupts_and_counts_a_fall():
    traj, _, _ = _synthetic()
    n_apex = len(find_apexes(traj, 0)[0])
    traj, _, _ = _synthetic(fall_at=520)  # mid-flight of the hop that lifts off at 5.1 s
    m = env_metrics(traj, 0, 0.3)
    assert m["falls"] == 1 and m["fall_times"] == [5.21]
    assert len(m["apex_heights"]) == n_apex - 1


def test_drift_and_heading_over_the_steady_window():
    # 2 cm/s sideways at 1 m/s forward over the steady window 3..10 s; the heading turns 0.5 rad/s, through +-pi.
    traj, _, _ = _synthetic(vy=0.02, yaw_rate=0.5)
    m = env_metrics(traj, 0, 0.3)
    assert m["lateral_drift_m"] == pytest.approx(0.02 * 7.0)
    assert m["drift_per_5m"] == pytest.approx(0.02 * 7.0 / 7.0 * 5.0)
    assert m["heading_change_rad"] == pytest.approx(0.5 * 7.0)  # unwrapped: more than pi
    m = env_metrics(traj, 0, 0.5)  # a later window: 5..10 s
    assert m["lateral_drift_m"] == pytest.approx(0.1) and m["heading_change_rad"] == pytest.approx(2.5)
    traj, _, _ = _synthetic(vx=0.05, vy=-0.02)  # 0.35 m of travel: too little for a per-5-m figure
    m = env_metrics(traj, 0, 0.3)
    assert m["lateral_drift_m"] == pytest.approx(0.14) and m["drift_per_5m"] is None
    traj, _, _ = _synthetic(vy=0.02, fall_at=520)  # a reset in the window: position and heading jump
    m = env_metrics(traj, 0, 0.3)
    assert m["lateral_drift_m"] is None and m["drift_per_5m"] is None and m["heading_change_rad"] is None
    traj, _, _ = _synthetic(vy=0.02, fall_at=100)  # ... but a fall in the transient does not count
    assert env_metrics(traj, 0, 0.3)["lateral_drift_m"] == pytest.approx(0.14)


def test_settle_time_of_synthetic_step_responses():
    dt, t_step, v0, v1 = 0.01, 2.0, 0.5, 1.5
    t = np.arange(1001) * dt
    tau = t - t_step
    hop = 0.3 * np.sin(2 * np.pi * t / 0.5)  # one hop per 0.5 s: the window mean removes it
    # A 2 s ramp from v0 to v1 (plus the hop) enters the +-0.1 band at 1.8 s after the step, for good.
    ramp = np.where(tau < 0, v0, np.minimum(v0 + (v1 - v0) * tau / 2.0, v1)) + hop
    assert eg.settle_time(t, ramp, v1, t_step) == pytest.approx(1.8, abs=0.02)
    mean, on_ramp = eg.window_mean(t, ramp, t_step), (tau > 0.3) & (tau < 1.7)
    assert np.all(np.isnan(mean[tau < 0])) and np.allclose(mean[on_ramp], (ramp - hop)[on_ramp], atol=0.01)
    assert eg.settle_time(t, np.where(tau < 0, v0, v1) + hop, v1, t_step) == 0.0  # an ideal step
    # In the band from 1 s, overshoots by 0.3 from 2 s to 3 s, back after: a centred 0.5 s window that
    # overlaps the overshoot by less than a third has its mean within 0.1.
    overshoot = np.where(tau < 1.0, v0, np.where((tau >= 2.0) & (tau < 3.0), v1 + 0.3, v1)) + hop
    assert eg.settle_time(t, overshoot, v1, t_step) == pytest.approx(3.0 + 0.25 - 0.5 / 3, abs=0.02)
    assert eg.settle_time(t, np.where(tau < 0, v0, v1 + 0.15) + hop, v1, t_step) is None  # settles off the band
    assert eg.settle_time(t, np.where(tau < 7.8, v0, v1), v1, t_step) is None  # in the band for < 1 window
    assert eg.settle_time(t, np.full_like(t, np.nan), v1, t_step) is None
    assert eg.settle_time(t, ramp, v1, 9.8) is None  # less than one window after the step
    # Per env: an env that resets after the step has no settle time.
    v = np.stack([ramp, ramp], 1)
    done = np.zeros((1000, 2), bool)
    done[600, 1] = True
    assert eg.step_settle_times(t, v, done, v1, t_step) == [pytest.approx(1.8, abs=0.02), None]
    schedule = eg.step_schedule(10, 0.1, 3, v0, v1, 0.45)
    assert schedule.shape == (10, 3) and np.all(schedule[:5] == v0) and np.all(schedule[5:] == v1)


def test_grid_cells_and_targets():
    cells, vx, z = eg.grid_commands((0.0, 2.0), (0.35, 0.5, 0.65), 2)
    assert cells == [(0.0, 0.35), (0.0, 0.5), (0.0, 0.65), (2.0, 0.35), (2.0, 0.5), (2.0, 0.65)]
    assert vx.tolist() == [0.0] * 6 + [2.0] * 6 and z.tolist() == [0.35, 0.35, 0.5, 0.5, 0.65, 0.65] * 2

    def metrics(vx_mean, apex_err, hop_hz, falls):
        s = summarize
        return {
            "mean_power_w": s([2.0]),
            "vx_mean": s([vx_mean]),
            "apex_height_error": s([apex_err]),
            "hop_frequency_hz": s([hop_hz]),
            "drift_per_5m": s([0.05]),
            "falls": s(falls),
        }

    ok = eg.cell_summary(1.0, 0.5, metrics(1.09, 0.04, 2.0, [0, 0]))
    assert ok["vx_abs_error"] == pytest.approx(0.09) and ok["ok"]
    assert eg.cell_summary(2.0, 0.5, metrics(1.86, 0.04, 2.0, [0]))["vx_ok"]  # 0.15 allowed at 2 m/s
    assert not eg.cell_summary(1.0, 0.5, metrics(0.86, 0.04, 2.0, [0]))["vx_ok"]
    bad = eg.cell_summary(1.0, 0.5, metrics(1.0, None, 0.5, [1, 2]))
    assert bad["falls"] == 3 and not (bad["apex_ok"] or bad["no_falls"] or bad["hops"] or bad["ok"])
    table = eg.grid_table([ok, bad])
    assert table.startswith("1 of 2 cells") and table.count("\n| 1 | 0.5 |") == 2
    # the cell's power floor (docs/optimal_floor.json: 1.360 W at 1 m/s and 0.5 m) and the ratio to it
    assert ok["floor_w"] == pytest.approx(1.36, abs=5e-4) and ok["floor_ratio"] == pytest.approx(2.0 / ok["floor_w"])
    assert "| 1 | 0.5 | 2.00 | 1.360 | 1.5 |" in table
    no_floor = eg.cell_summary(2.0, 0.5, metrics(1.9, 0.04, 2.0, [0]))  # no periodic hop found there
    assert no_floor["floor_w"] is None and no_floor["floor_ratio"] is None


def test_summary_is_mean_with_student_t_interval():
    s = summarize([1.0, 2.0, 3.0, None])
    assert s["n"] == 3 and s["mean"] == pytest.approx(2.0) and s["std"] == pytest.approx(1.0)
    assert s["ci95"] == pytest.approx([2.0 - 4.303 / math.sqrt(3), 2.0 + 4.303 / math.sqrt(3)])
    assert s["per_env"] == [1.0, 2.0, 3.0, None]
    assert summarize([None])["mean"] is None and t975(100) == 1.96


def test_restitution_mapping_is_the_linear_contact_relation():
    assert restitution_to_dampratio(0.0) == 1.0
    for e in (0.05, 0.3, 0.7, 0.95):
        zeta = restitution_to_dampratio(e)
        assert 0 < zeta < 1
        assert math.exp(-zeta * math.pi / math.sqrt(1 - zeta**2)) == pytest.approx(e)
        assert dampratio_to_restitution(zeta) == pytest.approx(e)
    with pytest.raises(ValueError):
        restitution_to_dampratio(1.0)


def test_efficiency_map_matches_the_motor_model_on_the_load_curve():
    cfg = MotorConfig()
    w = np.linspace(100.0, cfg.omega_max, 50)
    assert np.allclose(efficiency_map(w, cfg.k_m * w**2, cfg), motor_power_from_omega(w, cfg)["efficiency"])
    # Off the curve: zero load does no work; more load at a given speed moves along eq. (2)-(3).
    assert np.all(efficiency_map(w, 0.0, cfg) == 0.0)


def test_euler_pitch_of_a_rotation_about_y():
    angle = 0.3
    q = np.array([0.0, math.sin(angle / 2), 0.0, math.cos(angle / 2)])
    roll, pitch, yaw = euler_zyx(q)
    assert pitch == pytest.approx(angle) and roll == pytest.approx(0.0) and yaw == pytest.approx(0.0)


# ------------------------------------------------------------------------------------- baselines end to end


@pytest.fixture(scope="module")
def zero_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("eval_zero")
    argv = ["--policy", "zero", "--num-envs", "2", "--duration", "1.5"]
    assert main([*argv, "--out", str(out), "--no-progress"]) == 0
    return out


@pytest.fixture(scope="module")
def hover_run(tmp_path_factory):
    """The hover baseline as a 2-speed sweep (1 trial each): exercises --sweep and its figure too."""
    out = tmp_path_factory.mktemp("eval_hover")
    argv = ["--policy", "hover", "--sweep", "--sweep-speeds", "0.5", "1.5", "--trials", "1", "--duration", "2"]
    assert main([*argv, "--z", "0.4", "--out", str(out), "--no-progress"]) == 0
    return out


@pytest.fixture(scope="module")
def grid_run(tmp_path_factory):
    """The hover baseline on a 2 x 2 command grid, 2 trials per cell: 8 envs in one rollout."""
    out = tmp_path_factory.mktemp("eval_grid")
    argv = ["--policy", "hover", "--grid", "--grid-speeds", "0", "1.5", "--grid-heights", "0.35", "0.6"]
    assert main([*argv, "--trials", "2", "--duration", "1.5", "--out", str(out), "--no-progress"]) == 0
    return out


@pytest.fixture(scope="module")
def step_run(tmp_path_factory):
    """The hover baseline through a command step 0 -> 1 m/s at 0.5 s, 2 envs."""
    out = tmp_path_factory.mktemp("eval_step")
    argv = ["--policy", "hover", "--step", "0", "1", "--step-time", "0.5", "--num-envs", "2", "--duration", "2"]
    assert main([*argv, "--out", str(out), "--no-progress"]) == 0
    return out


def _metrics(out: Path) -> dict:
    return json.loads((out / "metrics.json").read_text())


DOCS = (Path(__file__).resolve().parent.parent / "docs" / "EVALUATION.md").read_text()
PAPER_FIGURES = [FIGURES[k] for k in ("kinematics", "vertical_phase", "power", "efficiency_map", "pitch_phase")]
RUN_FIGURES = {
    "zero_run": PAPER_FIGURES,
    "hover_run": [*PAPER_FIGURES, FIGURES["tracking"]],
    "grid_run": [FIGURES["grid"]],
    "step_run": [*PAPER_FIGURES, FIGURES["step"]],
}


def _assert_png_not_blank(path: Path) -> None:
    import matplotlib.image

    assert path.read_bytes()[:8] == PNG_MAGIC, path
    pixels = matplotlib.image.imread(path)[..., :3]
    colours = np.unique(np.round(pixels[::4, ::4] * 255).astype(np.int32) @ [65536, 256, 1])
    assert pixels.std() > 0.05 and len(colours) > 50, path


@pytest.mark.parametrize("run", list(RUN_FIGURES))
def test_metrics_have_the_documented_keys_and_every_figure(run, request):
    out = request.getfixturevalue(run)
    m = _metrics(out)
    n = m["settings"]["num_envs"]
    assert n == (8 if run == "grid_run" else 2)
    for key in SCALAR_METRICS:
        s = m[key]
        assert set(s) == {"mean", "ci95", "std", "n", "per_env"} and len(s["per_env"]) == n, key
        for v in [s["mean"], *s["ci95"], *s["per_env"]]:
            assert v is None or math.isfinite(v), key
    for key in ALWAYS_DEFINED:
        assert m[key]["n"] == n and all(math.isfinite(v) for v in m[key]["per_env"]), key
    for key in EVENT_LISTS:
        assert len(m[key]) == n and all(isinstance(x, list) for x in m[key]), key
    for key in m:
        assert f"`{key}`" in DOCS, f"metrics.json key {key} is not in docs/EVALUATION.md"
    assert sorted(m["figures"]) == sorted(RUN_FIGURES[run])
    for name in RUN_FIGURES[run]:
        _assert_png_not_blank(out / name)
    traj = Trajectory.load(out / "trajectory.npz")
    assert traj.num_envs == n and traj.pos_w.shape[0] == traj.num_steps + 1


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


def test_grid_runs_every_cell_with_its_command(grid_run):
    m = _metrics(grid_run)
    cells = [(0.0, 0.35), (0.0, 0.6), (1.5, 0.35), (1.5, 0.6)]
    assert m["command"] == {"vx": None, "z": None}
    assert m["grid"]["speeds"] == [0.0, 1.5] and m["grid"]["heights"] == [0.35, 0.6] and m["grid"]["trials"] == 2
    assert [(c["vx_cmd"], c["z_tgt"]) for c in m["grid"]["cells"]] == cells
    assert [(c["vx_cmd"], c["z_tgt"]) for c in m["grid_summary"]["cells"]] == cells
    # Cell c owns envs 2c, 2c + 1: their pinned commands are the cell's, all the rollout long.
    traj = Trajectory.load(grid_run / "trajectory.npz")
    for c, (v, z) in enumerate(cells):
        assert np.all(traj.v_x_cmd[:, 2 * c : 2 * c + 2] == v) and np.allclose(traj.z_tgt[:, 2 * c : 2 * c + 2], z)
        assert m["grid"]["cells"][c]["metrics"]["vx_mean"]["per_env"] == m["vx_mean"]["per_env"][2 * c : 2 * c + 2]
    # ... and the hover controller follows them: faster at 1.5 m/s, higher at 0.6 m.
    vx = {(c["vx_cmd"], c["z_tgt"]): c["vx_mean"] for c in m["grid_summary"]["cells"]}
    z = {(c["vx_cmd"], c["z_tgt"]): c["metrics"]["z_mean"]["mean"] for c in m["grid"]["cells"]}
    for h in (0.35, 0.6):
        assert vx[(1.5, h)] > vx[(0.0, h)] + 0.3
    for v in (0.0, 1.5):
        assert z[(v, 0.6)] > z[(v, 0.35)] + 0.1
    assert m["grid_summary"]["targets"] == eg.grid_targets()
    for c in m["grid_summary"]["cells"]:
        assert c["vx_abs_error"] == pytest.approx(abs(c["vx_mean"] - c["vx_cmd"]))
        assert c["vx_ok"] == (c["vx_abs_error"] <= 0.1) and c["no_falls"] == (c["falls"] == 0)
        assert not c["apex_ok"] and not c["hops"] and not c["ok"]  # hovering: no apex, no hop
    assert m["grid_cells_met"] == 0
    table = (grid_run / "grid.md").read_text()
    assert "0 of 4 cells meet all four targets" in table
    rows = [line.split(" | ")[:2] for line in table.splitlines() if line.startswith("| ") and line[2].isdigit()]
    assert rows == [[f"| {v:g}", f"{h:g}"] for v, h in cells]


def test_step_switches_the_command_at_the_step_time(step_run):
    m = _metrics(step_run)
    traj = Trajectory.load(step_run / "trajectory.npz")
    k = 50  # 0.5 s at the 100 Hz control rate
    assert np.all(traj.v_x_cmd[:k] == 0.0) and np.all(traj.v_x_cmd[k:] == 1.0)
    st = m["step"]
    assert (st["v0"], st["v1"], st["t_step"], st["window_s"], st["tolerance_m_s"]) == (0.0, 1.0, 0.5, 0.5, 0.1)
    assert m["command"] == {"vx": 1.0, "z": 0.4} and m["settings"]["steady_window_s"] == [0.5, 2.0]
    assert len(st["settled"]) == 2 and st["settle_time_s"]["n"] == sum(st["settled"])
    for settled, s in zip(st["settled"], st["settle_time_s"]["per_env"], strict=True):
        assert settled == (s is not None) and (s is None or 0.0 <= s <= 1.0)
    # The hover controller answers the step: it speeds up after it, having held ~0 before.
    vx = traj.lin_vel_w[:, :, 0]
    assert np.all(np.abs(vx[k]) < 0.3) and np.all(vx[-1] > vx[k] + 0.3)
    assert m["vx_rms_error"]["mean"] > 0.1  # the steady window holds the step response


def test_zero_policy_is_passive(zero_run):
    m = _metrics(zero_run)
    assert all(p < 0.05 for p in m["mean_power_w"]["per_env"])  # only the motors' static current
    assert all(len(td) >= 1 for td in m["touchdown_times"])  # it drops onto its leg


def test_compare_writes_the_table_and_figures(zero_run, hover_run, tmp_path, capsys):
    out = tmp_path / "cmp"
    assert main(["--compare", str(hover_run), str(zero_run / "metrics.json"), "--out", str(out)]) == 0
    table = (out / "comparison.md").read_text()
    rows = [line for line in table.splitlines() if line.startswith("| hover") or line.startswith("| zero")]
    assert len(rows) == 2 and "(reference)" in rows[0]
    for name in ("power_comparison", "pitch_phase_comparison"):
        assert (out / FIGURES[name]).read_bytes()[:8] == PNG_MAGIC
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
    from hopnewton.env.env import HopEnv
    from hopnewton.rl.export import export_policy
    from hopnewton.util.config_tree import to_jsonable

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
    a = resolve_policy(str(run / "model_0.pt"))
    b = resolve_policy(str(run / "exported" / "policy.pt"))
    assert (a.kind, b.kind) == ("checkpoint", "torchscript") and a.task == b.task == "hop_forward"
    assert a.vx_range == b.vx_range == (0.0, 2.0) and resolve_policy(str(run)).path == run / "model_0.pt"
    obs = torch.randn(2, 18)
    u_a = make_policy(a, env).act(obs)
    u_b = make_policy(b, env).act(obs)
    assert u_a.shape == (2, 4) and torch.allclose(u_a, u_b, atol=1e-6)
    assert torch.all((u_a >= 0) & (u_a <= 1))


def test_checkpoint_end_to_end(checkpoint, tmp_path):
    run, _ = checkpoint
    out = tmp_path / "ck"
    argv = ["--checkpoint", str(run / "model_0.pt"), "--num-envs", "2", "--duration", "0.5", "--no-figures"]
    assert main([*argv, "--vx", "1.0", "--mass-scale", "1.1", "--restitution", "0.3", "--out", str(out)]) == 0
    m = _metrics(out)
    assert m["policy"]["kind"] == "checkpoint" and m["command"] == {"vx": 1.0, "z": 0.4}
    assert m["settings"]["mass_scale"] == pytest.approx([1.1, 1.1])
    # that the damping ratio reaches the solver's contacts: tests/test_env.py::test_contact_damping_reaches_the_solver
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
    assert main([*argv, "--no-progress"]) == 2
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


def test_bad_grid_and_step_input_is_one_line_and_exit_2(tmp_path, capsys):
    hover = ["--policy", "hover"]
    _fails([*hover, "--grid", "--sweep"], capsys, "--sweep and --grid cannot be combined")
    _fails([*hover, "--grid", "--step", "0", "1"], capsys, "--grid and --step cannot be combined")
    _fails(["--compare", "hover", "zero", "--grid"], capsys, "--grid and --compare cannot be combined")
    _fails(["--compare", "hover", "zero", "--step", "0", "1"], capsys, "--step and --compare cannot be combined")
    _fails([*hover, "--grid-speeds", "1"], capsys, "--grid-speeds needs --grid")
    _fails([*hover, "--step-time", "1"], capsys, "--step-time needs --step")
    _fails([*hover, "--grid", "--grid-speeds", "1", "nan"], capsys, "--grid-speeds must be finite")
    _fails([*hover, "--grid", "--grid-heights", "inf"], capsys, "--grid-heights must be finite")
    _fails([*hover, "--grid", "--grid-heights", "0.4", "0.4"], capsys, "has a value twice")
    _fails([*hover, "--grid", "--vx", "1"], capsys, "do not apply to --grid")
    _fails([*hover, "--step", "0", "1", "--vx", "1"], capsys, "--vx does not apply to --step")
    _fails([*hover, "--step", "nan", "1"], capsys, "two finite speeds")
    _fails([*hover, "--step", "0", "1", "--step-time", "0"], capsys, "--step-time must be in (0, --duration 10)")
    _fails([*hover, "--step", "0", "1", "--duration", "2", "--step-time", "2"], capsys, "must be in (0, --duration 2)")
    ck = _fake_checkpoint(tmp_path / "c")
    _fails(["--checkpoint", str(ck), "--grid", "--grid-speeds", "1", "3"], capsys, "grid speed 3 is outside")
    _fails(["--checkpoint", str(ck), "--grid", "--grid-heights", "0.9"], capsys, "grid height 0.9 is outside")
    _fails(["--checkpoint", str(ck), "--step", "0", "2.5"], capsys, "--step speed 2.5 is outside")
    for empty in ({"grid_speeds": ()}, {"grid_heights": ()}):
        with pytest.raises(EvalError, match="needs at least one value"):
            check_args(EvalArgs(policy="hover", grid=True, **empty))


def test_env_config_comes_from_the_run_with_this_checkouts_asset():
    import tasks
    from hopnewton import DEFAULT_ASSET
    from hopnewton.util.config_tree import to_jsonable

    cfg, _ = tasks.load("hop_forward")
    run_env = to_jsonable(cfg)
    run_env["sim"]["asset"] = "/gpu-host/checkout/usd/hopper.usda"
    run_env["motor"]["tau_s"] = 0.03  # a physics override of the training run is kept
    source = PolicySource("checkpoint", "x", "hop_forward", None, (0.0, 2.0), (0.35, 0.65), {"env": run_env})
    out = build_env_config(source, EvalArgs(policy="hover", duration_s=3.0), 4, (1.0, 1.0), 0.5)
    assert out.sim.asset == DEFAULT_ASSET and out.motor.tau_s == 0.03
    assert (out.num_envs, out.vx_cmd_range, out.z_tgt_range) == (4, (1.0, 1.0), (0.5, 0.5))
    assert not out.randomization.enabled and out.init_vx_fraction == (0.0, 0.0) and out.episode_length_s > 3.0
    grid = build_env_config(source, EvalArgs(policy="hover", grid=True), 8, (0.0, 1.5), (0.35, 0.6))
    assert (grid.vx_cmd_range, grid.z_tgt_range) == ((0.0, 1.5), (0.35, 0.6))  # every cell's command is inside
