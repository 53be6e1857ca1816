"""Physics of the simulation core on the CPU: passive drop, hover, sign conventions, resets."""

import numpy as np
import pytest
import warp as wp

from hopnewton.physics.analytic import spring_mass_stance
from hopnewton.physics.graph import CapturedStep
from hopnewton.physics.sim import HopperSim, SimConfig

G = 9.81


@pytest.fixture(scope="module")
def sim():
    return HopperSim(4, "cpu")


def _reset_all(sim, z=0.4, q_leg=0.0):
    n = sim.num_envs
    q = np.tile(np.array([0, 0, z, 0, 0, 0, 1, q_leg], np.float32), (n, 1))
    qd = np.zeros((n, 7), np.float32)
    sim.reset(wp.array(np.ones(n, bool), dtype=wp.bool), wp.array(q, dtype=float), wp.array(qd, dtype=float))
    sim.rotor_thrust_n.zero_()


def _record_drop(sim, seconds):
    """Per-substep z, vz, leg compression, contact of env 0 for a passive drop."""
    rows = []
    for _ in range(int(seconds / sim.config.physics_dt_s)):
        sim.substep()
        rows.append(
            (sim.pos_w.numpy()[0, 2], sim.lin_vel_w.numpy()[0, 2], sim.leg_q.numpy()[0], sim.contact.numpy()[0])
        )
    return np.array(rows)


def test_passive_drop_matches_spring_mass(sim):
    _reset_all(sim, z=0.4)
    rec = _record_drop(sim, 2.0)
    z, vz, q, c = rec.T
    dt = sim.config.physics_dt_s
    td = np.flatnonzero(np.diff(c) > 0) + 1
    lo = np.flatnonzero(np.diff(c) < 0) + 1
    assert len(td) >= 3 and len(lo) >= 3, "expected at least three hops in 2 s"
    # First stance: touchdown speed from the sim, stance from the analytic damped spring-mass.
    v_td = -vz[td[0] - 1]
    ref = spring_mass_stance(sim.asset.body_mass_kg, sim.asset.leg_stiffness_n_m, sim.asset.leg_damping_ns_m, v_td)
    stance = (lo[0] - td[0]) * dt
    q_max = q[td[0] : lo[0]].max()
    print(
        f"v_td {v_td:.3f} m/s  stance {stance * 1e3:.1f} ms (analytic {ref.duration_s * 1e3:.1f})  "
        f"max compression {q_max * 1e3:.1f} mm (analytic {ref.max_compression_m * 1e3:.1f})"
    )
    assert stance == pytest.approx(ref.duration_s, rel=0.05)
    assert q_max == pytest.approx(ref.max_compression_m, rel=0.05)
    # Touchdown speed from free fall of the foot (the sim's ground contact starts 1 mm above ground).
    fall = 0.4 - sim.asset.leg_rest_length_m - sim.asset.foot_radius_m
    assert v_td == pytest.approx(np.sqrt(2 * G * fall), rel=0.02)
    # Apex heights between stances decay and never grow.
    apexes = [z[lo[i] : td[i + 1]].max() for i in range(len(td) - 1) if i + 1 < len(td)]
    assert len(apexes) >= 2
    assert all(b < a for a, b in zip(apexes, apexes[1:], strict=False)), apexes
    assert apexes[0] < 0.4


def test_hover_holds_altitude_and_attitude(sim):
    _reset_all(sim, z=0.5)
    sim.rotor_thrust_n.fill_(sim.asset.total_mass_kg * G / 4.0)
    for _ in range(200):  # 2 s
        sim.step()
    pos = sim.pos_w.numpy()
    quat = sim.quat_w.numpy()
    np.testing.assert_allclose(pos[:, 2], 0.5, atol=1e-3)
    np.testing.assert_allclose(pos[:, :2], 0.0, atol=1e-3)
    np.testing.assert_allclose(np.abs(quat[:, 3]), 1.0, atol=1e-5)
    assert not sim.contact.numpy().any()


@pytest.mark.parametrize(
    ("delta", "axis", "sign"),
    [
        ((0, 0, 1, 1), 0, +1),  # more thrust on the left rotors (+y): roll rate about +x_body
        ((1, 0, 0, 1), 1, -1),  # more thrust on the front rotors (+x): nose up, negative pitch rate about y
        ((0, 1, 0, 1), 2, -1),  # more thrust on the CCW rotors (spin +1): body yaws clockwise (-z)
    ],
)
def test_differential_thrust_signs(sim, delta, axis, sign):
    _reset_all(sim, z=0.5)
    hover = sim.asset.total_mass_kg * G / 4.0
    sim.rotor_thrust_n.assign(np.tile(hover * (1.0 + 0.05 * np.array(delta, np.float32)), (sim.num_envs, 1)))
    for _ in range(5):
        sim.step()
    w_b = sim.ang_vel_b.numpy()[0]
    assert np.sign(w_b[axis]) == sign and abs(w_b[axis]) > 1e-2, w_b
    others = [i for i in range(3) if i != axis]
    assert np.all(np.abs(w_b[others]) < 1e-3 * max(1.0, abs(w_b[axis]) * 1e3)), w_b


def test_masked_reset_touches_only_masked_envs(sim):
    _reset_all(sim, z=0.5)
    sim.rotor_thrust_n.fill_(sim.asset.total_mass_kg * G / 4.0)
    sim.step()
    before = sim.state.joint_q.numpy().reshape(sim.num_envs, 8).copy()
    q = np.tile(np.array([1.0, 2.0, 0.3, 0, 0, 0, 1, 0.01], np.float32), (sim.num_envs, 1))
    qd = np.tile(np.array([0.5, 0, 0, 0, 0, 0, 0], np.float32), (sim.num_envs, 1))
    mask = np.array([True, False, True, False])
    sim.reset(wp.array(mask, dtype=wp.bool), wp.array(q, dtype=float), wp.array(qd, dtype=float))
    after = sim.state.joint_q.numpy().reshape(sim.num_envs, 8)
    np.testing.assert_allclose(after[~mask], before[~mask])
    np.testing.assert_allclose(after[mask], q[mask])
    np.testing.assert_allclose(sim.pos_w.numpy()[mask], [[1.0, 2.0, 0.3]] * 2, atol=1e-6)
    np.testing.assert_allclose(sim.lin_vel_w.numpy()[mask, 0], 0.5, atol=1e-6)
    np.testing.assert_allclose(sim.leg_q.numpy()[mask], 0.01, atol=1e-7)


def test_graph_replay_equals_eager():
    """The captured control step gives the same trajectory as eager stepping."""
    runs = []
    for enabled in (False, True):
        sim = HopperSim(2, "cpu")
        sim.rotor_thrust_n.fill_(0.2)
        step = CapturedStep(sim.step, sim.device, enabled=enabled)
        traj = []
        for _ in range(30):
            step()
            traj.append(sim.state.joint_q.numpy().copy())
        runs.append(np.array(traj))
    np.testing.assert_array_equal(runs[0], runs[1])


def test_bad_config():
    with pytest.raises(ValueError, match="substeps"):
        SimConfig(substeps=3)


@pytest.mark.skipif(not wp.is_cuda_available(), reason="needs CUDA")
def test_cpu_and_cuda_agree():
    trajs = []
    for device in ("cpu", "cuda:0"):
        sim = HopperSim(2, device)
        sim.rotor_thrust_n.assign(np.array([[0.2, 0.25, 0.2, 0.25], [0.0, 0.0, 0.0, 0.0]], np.float32))
        step = CapturedStep(sim.step, sim.device)
        traj = []
        for _ in range(50):
            step()
            traj.append(sim.pos_w.numpy().copy())
        trajs.append(np.array(traj))
    np.testing.assert_allclose(trajs[0], trajs[1], atol=2e-4)
