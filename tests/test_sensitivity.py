"""Impact sensitivity: tape gradients vs central finite differences, eq. (1), closed forms, kernel, CLI."""

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import warp as wp

from hopnewton.tools import sensitivity as S

REPO = Path(__file__).resolve().parent.parent


def _penalty_rebound_np(kd: float, ke: float, m: float, dt: float = 1e-6) -> float:
    """Float64 semi-implicit integration of f = -ke d - kd min(v, 0) on an isolated mass, from v = -1."""
    x, v = 0.0, -1.0
    while not (x > 0.0 and v > 0.0):
        f = (-ke * x - kd * min(v, 0.0)) if x <= 0.0 else 0.0
        v += f / m * dt
        x += v * dt
    return v


@pytest.mark.parametrize("kd", [2.0, 10.0, 20.0, 30.0])
def test_restitution_closed_form_matches_integration(kd):
    ke, m = 1.0e4, 0.01  # zeta = kd / 20: 0.1, 0.5, 1.0, 1.5
    assert S.restitution_from_kd(kd, ke, m) == pytest.approx(_penalty_rebound_np(kd, ke, m), abs=2e-3)


def test_restitution_limits():
    assert S.restitution_from_zeta(0.0) == 1.0
    assert S.restitution_from_zeta(1.0) == pytest.approx(math.exp(-1.0))
    assert S.restitution_from_zeta(1.0 - 1e-6) == pytest.approx(S.restitution_from_zeta(1.0 + 1e-6), abs=1e-5)
    e = [S.restitution_from_zeta(z) for z in np.linspace(0.01, 3.0, 50)]
    assert np.all(np.diff(e) < 0.0)
    with pytest.raises(ValueError):
        S.restitution_from_zeta(-0.1)


def _inertia() -> S.HopperInertia:
    return S.HopperInertia(
        body_mass_kg=0.089,
        foot_mass_kg=0.010,
        body_inertia_kgm2=np.diag([3.45e-5, 3.45e-5, 5.75e-5]),
        foot_inertia_kgm2=np.diag([4e-7, 4e-7, 4e-7]),
        leg_rest_length_m=0.12,
        foot_radius_m=0.01,
    )


def test_saltation_vertical_touchdown():
    """Eq. (1) at a vertical touchdown: the body keeps its speed, the foot rebounds at -e v, no mass term."""
    p, e, v = _inertia(), 0.4, 1.3
    qdot_minus = np.array([0.0, 0.0, -v, 0.0, 0.0, 0.0, 0.0])
    qdot_plus = S.saltation_matrix(p, e) @ qdot_minus
    np.testing.assert_allclose(qdot_plus[:6], qdot_minus[:6], atol=1e-12)
    assert qdot_plus[2] + qdot_plus[6] == pytest.approx(e * v)  # foot velocity vz_b + qdot_leg
    jac = S.saltation_jacobian(p, e, qdot_minus)
    np.testing.assert_allclose(jac[:, 0], [0, 0, 0, 0, 0, 0, v], atol=1e-12)
    np.testing.assert_allclose(jac[:, 1], 0.0, atol=1e-8)
    assert S.condition_number(jac) == math.inf


def test_saltation_general_velocity():
    """Any pre-impact velocity: contact-point velocity after impact is (-e v_n, 0, 0); e = 1 keeps energy."""
    p = _inertia()
    rng = np.random.default_rng(3)
    m, j_c = S.saltation_terms(p)
    for _ in range(5):
        qdot_minus = rng.normal(size=7)
        for e in (0.0, 0.5, 1.0):
            qdot_plus = S.saltation_matrix(p, e) @ qdot_minus
            v_c = j_c @ qdot_plus
            np.testing.assert_allclose(v_c, [-e * (j_c @ qdot_minus)[0], 0.0, 0.0], atol=1e-10)
        # with e = 1 and no tangential impulse possible only normal energy is kept: check the normal-only map
        delta_n = np.eye(7) - np.linalg.solve(m, j_c[:1].T) @ np.linalg.inv(j_c[:1] @ np.linalg.solve(m, j_c[:1].T)) @ (
            2.0 * j_c[:1]
        )
        q_plus = delta_n @ qdot_minus
        assert q_plus @ m @ q_plus == pytest.approx(qdot_minus @ m @ qdot_minus)


def test_height_loss_kernel_matches_numpy():
    rng = np.random.default_rng(0)
    n_samples, sigma = 3, 2e-4
    z_meas = rng.normal(0.1, 0.01, size=(n_samples, 2))
    body_q = np.zeros((2, 7), np.float32)
    body_q[:, 6] = 1.0
    loss = wp.zeros(1, dtype=float, device="cpu")
    z_sim = np.zeros((n_samples, 2))
    z_meas_wp = wp.array(z_meas.astype(np.float32), dtype=float, device="cpu")
    index = wp.array([0, 1], dtype=int, device="cpu")
    weight = np.array([[1.0, 1.0], [1.0, 0.0], [0.5, 1.0]])
    weight_wp = wp.array(weight.astype(np.float32), dtype=float, device="cpu")
    for k in range(n_samples):
        z_sim[k] = rng.normal(0.1, 0.01, size=2)
        body_q[:, 2] = z_sim[k]
        q = wp.array(body_q, dtype=wp.transform, device="cpu")
        wp.launch(
            S.height_loss_kernel,
            dim=2,
            inputs=[q, index, z_meas_wp, weight_wp, k, 1.0 / sigma],
            outputs=[loss],
            device="cpu",
        )
    z_sim32 = z_sim.astype(np.float32).astype(np.float64)
    z_meas32 = z_meas.astype(np.float32).astype(np.float64)
    assert float(loss.numpy()[0]) == pytest.approx(S.height_loss_np(z_sim32, z_meas32, sigma, weight), rel=1e-4)


def test_foot_flight_weights_cut_at_relanding():
    r = 0.01
    foot = np.array([0.010, 0.0095, 0.012, 0.014, 0.012, 0.0101, 0.0098, 0.0099, 0.0101])
    z = np.stack([np.linspace(0.13, 0.10, len(foot)), foot], axis=1)
    w = S.foot_flight_weights(z, r)
    np.testing.assert_array_equal(w[:, 0], 1.0)
    np.testing.assert_array_equal(w[:, 1], [1, 1, 1, 1, 1, 1, 0, 0, 0])


@pytest.fixture(scope="module")
def sim():
    return S.TouchdownSim(S.ImpactConfig(device="cpu"), max_steps=12)


def test_leg_spring_imported(sim):
    assert sim.nominal_leg_k_n_m == pytest.approx(75.0)
    assert float(sim.model.joint_damping.numpy()[S.LEG_DOF]) == pytest.approx(0.05)


@pytest.mark.parametrize("leg_k", [75.0, 1000.0])
def test_tape_gradient_matches_central_fd(sim, leg_k):
    """J_xi = d qdot(3 ms after touchdown)/d(kd, m_b) from wp.Tape vs central differences (5 % steps)."""
    v_td, kd0, m0 = 1.0, sim.cfg.contact_kd_ns_m, sim.nominal_body_mass_kg
    sim.set_params(kd0, m0, leg_k)
    jac_tape, qdot_plus = sim.qdot_jacobian(v_td)
    assert qdot_plus[S.LEG_DOF] > 0.5  # the foot was stopped: the leg compresses
    jac_fd = np.zeros((7, 2))
    for col, p0 in enumerate((kd0, m0)):
        h = 0.05 * p0
        out = []
        for sign in (1.0, -1.0):
            kd, m = (kd0 + sign * h, m0) if col == 0 else (kd0, m0 + sign * h)
            sim.set_params(kd, m, leg_k)
            out.append(sim.qdot_after(v_td))
        jac_fd[:, col] = (out[0] - out[1]) / (2.0 * h)
    sim.set_params(kd0, m0, sim.nominal_leg_k_n_m)
    for col in range(2):
        assert np.linalg.norm(jac_fd[:, col]) > 1e-3
        err = np.linalg.norm(jac_tape[:, col] - jac_fd[:, col]) / np.linalg.norm(jac_fd[:, col])
        assert err < 0.05, (col, jac_tape[:, col], jac_fd[:, col])
    # the dominant entries agree one by one as well
    for row, col in ((S.LEG_DOF, 0), (2, 1), (S.LEG_DOF, 1)):
        assert jac_tape[row, col] == pytest.approx(jac_fd[row, col], rel=0.05)


@pytest.mark.parametrize("args", [["--stiffness", "-5"], ["--velocity", "0"], ["--stiffness", "abc"]])
def test_script_rejects_bad_input(args):
    proc = subprocess.run(
        [sys.executable, str(REPO / "scripts" / "sensitivity.py"), "--quick", *args],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode != 0
    err = [line for line in proc.stderr.splitlines() if line.strip() and not line.startswith(("Warp ", "   "))]
    assert len(err) == 1 and "error" in err[0], proc.stderr
    assert "Traceback" not in proc.stderr
