"""Motor model: Warp kernels against the float64 NumPy reference, and the paper's numbers (Table I, Sec. III)."""

import math

import numpy as np
import pytest
import warp as wp

from hopnewton.physics import motor
from hopnewton.physics.motor import MotorConfig

DEVICE = "cpu"
DT = 1e-3  # physics substep [s] (1 kHz)
SUBSTEPS = 10  # substeps per 10 ms control step
MASS_KG = 0.099
G = 9.81
# float32 kernel vs float64 reference: a chain of ~10 float32 operations with condition numbers O(1) stays
# within ~20 ulp (2.4e-6); 1e-5 leaves a 4x margin and is still ~1e4 tighter than any modelling effect.
RTOL32 = 1e-5


def f32(a):
    return wp.array(np.asarray(a, dtype=np.float32), dtype=wp.float32, device=DEVICE)


class Rotors:
    """Device buffers of N envs x 4 rotors, as the env holds them."""

    def __init__(self, n: int, omega0=None):
        self.omega = f32(np.zeros((n, 4)) if omega0 is None else omega0)
        self.thrust = wp.zeros((n, 4), dtype=wp.float32, device=DEVICE)
        self.thrust_sum = wp.zeros((n, 4), dtype=wp.float32, device=DEVICE)
        self.p_elec_sum = wp.zeros((n, 4), dtype=wp.float32, device=DEVICE)
        self.p_mech_sum = wp.zeros((n, 4), dtype=wp.float32, device=DEVICE)
        self.energy = wp.zeros(n, dtype=wp.float32, device=DEVICE)

    def substep(self, throttle: wp.array, cfg: MotorConfig, dt: float = DT) -> None:
        motor.motor_substep(
            throttle,
            self.omega,
            motor.motor_params(cfg),
            cfg.lag_alpha(dt),
            dt,
            self.thrust,
            self.thrust_sum,
            self.p_elec_sum,
            self.p_mech_sum,
            self.energy,
        )

    def zero_step_sums(self) -> None:
        motor.zero_step_sums(self.thrust_sum, self.p_elec_sum, self.p_mech_sum)


# ------------------------------------------------------------------------------------------------ config


def test_defaults_are_table_i():
    cfg = MotorConfig()
    assert (cfg.v_bat, cfg.r_mtr, cfg.r_dson, cfg.tau_s) == (3.7, 0.45, 0.085, 0.023)
    assert (cfg.kv_rpm_per_v, cfg.k_t, cfg.k_f, cfg.k_m) == (13500.0, 7.07e-4, 3.27e-8, 1.42e-10)
    assert (cfg.omega_max, cfg.i_static, cfg.d_v) == (3665.0, 0.05, 4.09e-5)


def test_torque_constant_matches_velocity_constant():
    """Table I is self-consistent: k_t = 60 / (2 pi Kv) = 7.0736e-4 N m/A vs the listed 7.07e-4 (0.05 %)."""
    cfg = MotorConfig()
    assert 60.0 / (2.0 * math.pi * cfg.kv_rpm_per_v) == pytest.approx(cfg.k_t, rel=1e-3)


@pytest.mark.parametrize("field", ["r_mtr", "r_dson", "k_f", "k_t", "k_m", "tau_s", "omega_max", "v_bat"])
@pytest.mark.parametrize("value", [0.0, -1.0, float("nan"), float("inf")])
def test_non_positive_parameter_raises_naming_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        MotorConfig(**{field: value})


@pytest.mark.parametrize("field", ["i_static", "d_v"])
def test_negative_loss_parameter_raises_naming_the_field(field):
    with pytest.raises(ValueError, match=field):
        MotorConfig(**{field: -1e-3})
    MotorConfig(**{field: 0.0})  # a lossless motor is allowed


def test_lag_alpha_rejects_non_positive_dt():
    with pytest.raises(ValueError, match="dt"):
        MotorConfig().lag_alpha(0.0)


# ----------------------------------------------------------------------------------- float64 reference


def test_hover_power_is_the_papers_baseline():
    """Four rotors at m g / 4 = 0.2428 N each: omega = 2724.9 rad/s, 4.645 W per rotor, 18.58 W in total,
    within 1 % of the paper's 18.59 W hovering baseline."""
    hover = motor.motor_power(MASS_KG * G / 4.0)
    assert float(hover["omega"]) == pytest.approx(2724.9, abs=0.1)
    assert float(hover["p_elec"]) == pytest.approx(4.645, abs=1e-3)
    assert 4.0 * float(hover["p_elec"]) == pytest.approx(18.59, rel=0.01)


def test_power_balance_and_decomposition():
    """Eq. (3) is the drive's input V I with V = k_t omega + I R_total, and P_waste = Joule + internal loss."""
    cfg = MotorConfig()
    out = motor.motor_power_from_omega(np.linspace(0.0, cfg.omega_max, 101), cfg)
    np.testing.assert_allclose(out["p_elec"], out["v_terminal"] * out["current"], rtol=1e-12)
    joule = out["current"] ** 2 * cfg.r_total
    internal = (cfg.i_static + cfg.d_v * out["omega"]) * out["omega"] * cfg.k_t
    np.testing.assert_allclose(out["p_waste"], joule + internal, rtol=1e-12)
    np.testing.assert_allclose(out["p_mech"], cfg.k_m * out["omega"] ** 3, rtol=1e-12)
    assert np.all(out["p_waste"] > 0.0)


def test_thrust_and_speed_references_agree():
    cfg = MotorConfig()
    thrust = np.linspace(0.0, cfg.f_max_n, 17)
    by_thrust = motor.motor_power(thrust, cfg)
    by_omega = motor.motor_power_from_omega(np.sqrt(thrust / cfg.k_f), cfg)
    for key, value in by_thrust.items():
        np.testing.assert_allclose(value, by_omega[key], rtol=1e-12, err_msg=key)
    np.testing.assert_allclose(by_thrust["thrust"], thrust, rtol=1e-12)
    assert float(by_thrust["omega"][-1]) == pytest.approx(cfg.omega_max, rel=1e-12)
    with pytest.raises(ValueError):
        motor.motor_power(-0.1, cfg)


def test_efficiency_has_an_interior_maximum():
    """eta = P_mech / P_elec over (0, omega_max] peaks inside the range: at omega = 1931.4 rad/s,
    F = 0.1220 N (throttle u = 0.278), eta = 0.6347; eta(omega_max) = 0.5825 and eta -> 0 as omega -> 0."""
    cfg = MotorConfig()
    omega = np.linspace(0.0, cfg.omega_max, 366_501)[1:]  # 0.01 rad/s spacing, omega = 0 excluded
    eta = motor.motor_power_from_omega(omega, cfg)["efficiency"]
    k = int(np.argmax(eta))
    assert 0 < k < len(omega) - 1
    assert eta[k] > eta[0] and eta[k] > eta[-1]

    peak = motor.efficiency_peak(cfg)
    assert peak["omega"] == pytest.approx(omega[k], abs=0.01)
    assert peak["efficiency"] == pytest.approx(eta[k], abs=1e-9)
    assert peak["omega"] == pytest.approx(1931.4, abs=0.1)
    assert peak["thrust"] == pytest.approx(0.1220, abs=1e-4)
    assert peak["throttle"] == pytest.approx(0.278, abs=1e-3)
    assert peak["efficiency"] == pytest.approx(0.6347, abs=1e-4)
    assert float(eta[-1]) == pytest.approx(0.5825, abs=1e-4)


# ------------------------------------------------------------------------------------------------ kernels


def test_sanitize_kernel_matches_reference_and_counts_bad_entries():
    rng = np.random.default_rng(0)
    raw = rng.uniform(-0.5, 1.5, size=(16, 4)).astype(np.float32)
    raw[0] = [0.0, 1.0, 0.5, 0.25]  # all valid, exact endpoints included
    raw[1] = [np.nan, np.inf, -np.inf, 0.5]
    raw[2] = [-1e-7, 1.0 + 1e-6, -0.0, 3e38]
    raw[3] = [np.nan, np.nan, np.nan, np.nan]
    expect_u, expect_bad = motor.sanitize_throttle_np(raw)
    assert expect_bad[0] == 0 and expect_bad[1] == 3 and expect_bad[2] == 3 and expect_bad[3] == 4
    np.testing.assert_array_equal(expect_u[1], [0.0, 0.0, 0.0, 0.5])
    np.testing.assert_array_equal(expect_u[2], [0.0, 1.0, 0.0, 1.0])

    raw_wp = f32(raw)
    throttle = wp.zeros((16, 4), dtype=wp.float32, device=DEVICE)
    bad = wp.zeros(16, dtype=wp.int32, device=DEVICE)
    motor.sanitize_throttle(raw_wp, throttle, bad)
    np.testing.assert_array_equal(throttle.numpy(), expect_u.astype(np.float32))
    np.testing.assert_array_equal(bad.numpy(), expect_bad)
    assert np.all(np.isfinite(throttle.numpy()))
    assert throttle.numpy().min() >= 0.0 and throttle.numpy().max() <= 1.0

    motor.sanitize_throttle(raw_wp, throttle, bad)  # the count is cumulative until zeroed
    np.testing.assert_array_equal(bad.numpy(), 2 * expect_bad)


def test_non_finite_action_never_reaches_the_physics():
    cfg = MotorConfig()
    raw = f32([[np.nan, np.inf, -np.inf, 2.0]])
    throttle = wp.zeros((1, 4), dtype=wp.float32, device=DEVICE)
    motor.sanitize_throttle(raw, throttle, wp.zeros(1, dtype=wp.int32, device=DEVICE))
    rotors = Rotors(1, omega0=np.full((1, 4), 2000.0))
    for _ in range(SUBSTEPS):
        rotors.substep(throttle, cfg)
    for a in (rotors.omega, rotors.thrust, rotors.p_elec_sum, rotors.p_mech_sum, rotors.energy):
        assert np.all(np.isfinite(a.numpy()))


def test_motor_substep_kernel_matches_reference():
    """20 control steps x 10 substeps of random throttles (with u = 0 and u = 1 rotors) on 8 envs."""
    cfg = MotorConfig()
    rng = np.random.default_rng(1)
    n, n_ctrl = 8, 20
    omega0 = rng.uniform(0.0, cfg.omega_max, size=(n, 4)).astype(np.float32)
    rotors = Rotors(n, omega0)
    omega_ref = omega0.astype(np.float64)
    energy_ref = np.zeros(n)
    for _ in range(n_ctrl):
        u = rng.uniform(0.0, 1.0, size=(n, 4)).astype(np.float32)
        u[0] = [0.0, 1.0, 0.0, 1.0]
        throttle = f32(u)
        rotors.zero_step_sums()
        sums_ref = {"thrust": 0.0, "p_elec": 0.0, "p_mech": 0.0}
        for _ in range(SUBSTEPS):
            rotors.substep(throttle, cfg)
            ref = motor.motor_substep_np(u, omega_ref, DT, cfg)
            omega_ref = ref["omega"]
            energy_ref += ref["energy_j"]
            for key in sums_ref:
                sums_ref[key] = sums_ref[key] + ref[key]
        np.testing.assert_allclose(rotors.omega.numpy(), omega_ref, rtol=RTOL32, atol=RTOL32 * cfg.omega_max)
        np.testing.assert_allclose(rotors.thrust.numpy(), ref["thrust"], rtol=RTOL32, atol=RTOL32 * cfg.f_max_n)
        p_max = float(motor.motor_power_from_omega(cfg.omega_max, cfg)["p_elec"])
        for key, arr in (("thrust", rotors.thrust_sum), ("p_elec", rotors.p_elec_sum), ("p_mech", rotors.p_mech_sum)):
            scale = SUBSTEPS * (cfg.f_max_n if key == "thrust" else p_max)
            np.testing.assert_allclose(arr.numpy(), sums_ref[key], rtol=RTOL32, atol=RTOL32 * scale, err_msg=key)
    # energy is a float32 running sum over 200 substeps: each add rounds by <= 0.5 ulp of the total
    n_sub = n_ctrl * SUBSTEPS
    np.testing.assert_allclose(rotors.energy.numpy(), energy_ref, rtol=RTOL32 + n_sub * 2.0**-24)
    # the u = 1 rotors are near omega_max and the u = 0 ones near 0 after 0.2 s = 8.7 tau
    decay = math.exp(-n_sub * DT / cfg.tau_s)
    assert np.all(rotors.omega.numpy()[0, [1, 3]] >= cfg.omega_max * (1.0 - decay) - 1e-3 * cfg.omega_max)
    assert np.all(rotors.omega.numpy()[0, [0, 2]] <= cfg.omega_max * decay + 1e-3 * cfg.omega_max)


@pytest.mark.parametrize("dt", [1e-3, 0.7e-3])
def test_throttle_step_reaches_63_percent_of_commanded_speed_after_tau(dt):
    """From rest, a throttle step reaches (1 - 1/e) = 63.2 % of omega_cmd within one substep of tau = 23 ms."""
    cfg = MotorConfig()
    u = np.array([[1.0, 0.5, 0.25, 0.01]], dtype=np.float32)
    omega_cmd = cfg.omega_max * np.sqrt(u.astype(np.float64))
    rotors = Rotors(1)
    throttle = f32(u)
    omega_ref = np.zeros((1, 4))
    n_sub = int(3 * cfg.tau_s / dt)
    history = np.empty((n_sub + 1, 4))
    history[0] = 0.0
    for k in range(1, n_sub + 1):
        rotors.substep(throttle, cfg, dt)
        omega_ref = motor.motor_substep_np(u, omega_ref, dt, cfg)["omega"]
        history[k] = rotors.omega.numpy()[0]
        np.testing.assert_allclose(history[k], omega_ref[0], rtol=RTOL32, atol=RTOL32 * cfg.omega_max)

    frac = history / omega_cmd
    target = 1.0 - math.exp(-1.0)
    for i in range(4):
        k_cross = int(np.argmax(frac[:, i] >= target))
        assert frac[k_cross, i] >= target and frac[k_cross - 1, i] < target
        assert abs(k_cross - cfg.tau_s / dt) <= 1.0 + 1e-9  # in substeps
    # the exact discretization has no error at the sample points: omega(k dt) / omega_cmd = 1 - exp(-k dt / tau)
    k = np.arange(n_sub + 1)[:, None]
    expect = np.broadcast_to(1.0 - np.exp(-k * dt / cfg.tau_s), frac.shape)
    np.testing.assert_allclose(frac, expect, rtol=RTOL32, atol=RTOL32)


def test_kernel_hover_draws_the_hover_power():
    """Steady-state kernel at the hover throttle m g / (4 F_max) = 0.553: step-mean P_elec sums to 18.58 W."""
    cfg = MotorConfig()
    u_hover = MASS_KG * G / 4.0 / cfg.f_max_n
    omega_hover = float(motor.motor_power(MASS_KG * G / 4.0, cfg)["omega"])
    rotors = Rotors(2, omega0=np.full((2, 4), omega_hover))
    throttle = f32(np.full((2, 4), u_hover))
    rotors.zero_step_sums()
    for _ in range(SUBSTEPS):
        rotors.substep(throttle, cfg)
    p_elec_mean = rotors.p_elec_sum.numpy() / SUBSTEPS
    thrust_mean = rotors.thrust_sum.numpy() / SUBSTEPS
    ref = motor.motor_power(MASS_KG * G / 4.0, cfg)
    np.testing.assert_allclose(p_elec_mean, float(ref["p_elec"]), rtol=RTOL32)
    np.testing.assert_allclose(thrust_mean.sum(axis=1), MASS_KG * G, rtol=RTOL32)
    np.testing.assert_allclose(p_elec_mean.sum(axis=1), 18.59, rtol=0.01)
    np.testing.assert_allclose(rotors.energy.numpy(), 4.0 * float(ref["p_elec"]) * SUBSTEPS * DT, rtol=RTOL32)


def test_zero_step_sums_clears_only_the_step_sums():
    cfg = MotorConfig()
    rotors = Rotors(2)
    rotors.substep(f32(np.full((2, 4), 0.5)), cfg)
    rotors.zero_step_sums()
    for a in (rotors.thrust_sum, rotors.p_elec_sum, rotors.p_mech_sum):
        assert not np.any(a.numpy())
    assert np.all(rotors.omega.numpy() > 0.0) and np.all(rotors.energy.numpy() > 0.0)
