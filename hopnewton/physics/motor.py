"""Rotor actuator model of the 8520 coreless motor + propeller (paper Sec. II-B, Table I).

Signal chain, per rotor, once per physics substep::

    raw action --sanitize--> u in [0, 1]
    u -> omega_cmd = sqrt(u F_max / k_f) = omega_max sqrt(u)              [rad/s]
    omega += (omega_cmd - omega) (1 - exp(-dt / tau_s))                     first-order lag, exact for a held command
    F        = k_f omega^2                                                  [N]     thrust
    tau_load = k_m omega^2                                                  [N m]   aerodynamic drag torque
    I_a      = tau_load / k_t + i_static + d_v omega                        [A]     eq. (2)
    P_elec   = I_a^2 R_total + tau_load omega + (i_static + d_v omega) omega k_t    [W]  eq. (3)
    P_mech   = tau_load omega                                               [W]
    P_waste  = P_elec - P_mech                                              [W]

Why the lag acts on rotor speed: the 0.023 s time constant is the motor's mechanical time constant (rotor +
propeller inertia against the motor torque), so it is the speed that lags the command. Thrust, drag torque,
current and power are then algebraic functions of that one state (the electrical time constant L/R of a
coreless motor is microseconds, far below a 1 ms substep), which keeps F, tau_load and P_elec mutually consistent.
A lag on thrust instead would rise faster than the real rotor (thrust ~ omega^2) and would leave omega, and so
the power, undefined. The power is the paper's quasi-static eq. (3) evaluated at the lagged speed: the rotor's
kinetic energy change (J omega d omega/dt) is not charged, as in the paper.

The Warp side (``@wp.func`` physics, thin ``*_kernel`` launches over envs) runs in float32; the float64 NumPy
references (``*_np``, ``motor_power``, ``motor_power_from_omega``) need no Warp and are what the tests and the
plot use. Importing this module compiles nothing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import warp as wp

from hopnewton.physics.asset import NUM_ROTORS as ASSET_NUM_ROTORS
from hopnewton.util.fields import check_numbers

NUM_ROTORS = wp.constant(ASSET_NUM_ROTORS)  # the asset's rotor count, as a constant of the kernels


@dataclass(frozen=True)
class MotorConfig:
    """Parameters of one rotor (8520 coreless motor, SI2302 MOSFET, Crazyflie propeller), paper Table I."""

    v_bat: float = 3.7
    """Battery voltage [V]. Not used by eq. (3); see ``motor_power_from_omega``'s ``v_terminal``."""
    r_mtr: float = 0.45
    """Dynamic motor (armature) resistance [ohm]."""
    r_dson: float = 0.085
    """MOSFET on-resistance [ohm], in series with the armature."""
    tau_s: float = 0.023
    """Motor (mechanical) time constant of the rotor-speed lag [s]."""
    kv_rpm_per_v: float = 13500.0
    """Velocity constant [RPM/V]; k_t = 60 / (2 pi Kv) = 7.07e-4 N m/A, consistent with ``k_t``."""
    k_t: float = 7.07e-4
    """Torque constant [N m/A] (equal to the back-EMF constant [V s/rad] in SI units)."""
    k_f: float = 3.27e-8
    """Thrust coefficient [N/(rad/s)^2]: F = k_f omega^2."""
    k_m: float = 1.42e-10
    """Drag torque coefficient [N m/(rad/s)^2]: tau_load = k_m omega^2."""
    omega_max: float = 3665.0
    """Maximum rotor speed [rad/s], reached at throttle u = 1."""
    i_static: float = 0.05
    """Static no-load current [A]."""
    d_v: float = 4.09e-5
    """Dynamic friction and iron loss coefficient [A/(rad/s)]."""

    def __post_init__(self) -> None:
        check_numbers(
            self, positive=("v_bat", "r_mtr", "r_dson", "tau_s", "kv_rpm_per_v", "k_t", "k_f", "k_m", "omega_max")
        )

    @property
    def r_total(self) -> float:
        """Series resistance of the drive loop, R_mtr + R_ds(on) [ohm]."""
        return self.r_mtr + self.r_dson

    @property
    def f_max_n(self) -> float:
        """Maximum thrust of one rotor, k_f omega_max^2 [N]."""
        return self.k_f * self.omega_max**2

    @property
    def yaw_torque_per_thrust(self) -> float:
        """Reaction (yaw) torque per newton of thrust, k_m / k_f [m]; tau_yaw = +-(k_m / k_f) F."""
        return self.k_m / self.k_f

    def lag_alpha(self, dt: float) -> float:
        """Blend factor 1 - exp(-dt / tau_s) of the exact discrete rotor-speed lag for a step of ``dt`` [s]."""
        if not dt > 0.0:
            raise ValueError(f"dt must be positive, got {dt!r}")
        return -math.expm1(-dt / self.tau_s)


# ------------------------------------------------------------------------------------------------ Warp side


@wp.struct
class MotorParams:
    """MotorConfig's numbers as kernel arguments (float32). Build with ``motor_params(cfg)``."""

    k_f: wp.float32
    k_m: wp.float32
    k_t: wp.float32
    r_total: wp.float32
    i_static: wp.float32
    d_v: wp.float32
    omega_max: wp.float32


def motor_params(cfg: MotorConfig | None = None) -> MotorParams:
    """The ``MotorParams`` struct for ``cfg`` (Table I defaults when None)."""
    cfg = cfg or MotorConfig()
    p = MotorParams()
    p.k_f = cfg.k_f
    p.k_m = cfg.k_m
    p.k_t = cfg.k_t
    p.r_total = cfg.r_total
    p.i_static = cfg.i_static
    p.d_v = cfg.d_v
    p.omega_max = cfg.omega_max
    return p


@wp.func
def omega_command(u: wp.float32, omega_max: wp.float32) -> wp.float32:
    """Commanded rotor speed [rad/s] for throttle u in [0, 1].

    omega_cmd = sqrt(u F_max / k_f) = omega_max sqrt(u), since F_max = k_f omega_max^2 (thrust linear in u).
    """
    return omega_max * wp.sqrt(wp.clamp(u, 0.0, 1.0))


@wp.func
def first_order_lag(x: wp.float32, x_cmd: wp.float32, alpha: wp.float32) -> wp.float32:
    """One exact step of dx/dt = (x_cmd - x) / tau with x_cmd held: x + (x_cmd - x) alpha, alpha = 1 - exp(-dt/tau)."""
    return x + (x_cmd - x) * alpha


@wp.func
def rotor_thrust(omega: wp.float32, p: MotorParams) -> wp.float32:
    """Thrust F = k_f omega^2 [N] at rotor speed omega [rad/s]."""
    return p.k_f * omega * omega


@wp.func
def armature_current(omega: wp.float32, p: MotorParams) -> wp.float32:
    """Armature current I_a = k_m omega^2 / k_t + i_static + d_v omega [A], eq. (2)."""
    return p.k_m * omega * omega / p.k_t + p.i_static + p.d_v * omega


@wp.func
def mechanical_power(omega: wp.float32, p: MotorParams) -> wp.float32:
    """Aerodynamic shaft power P_mech = tau_load omega = k_m omega^3 [W]."""
    return p.k_m * omega * omega * omega


@wp.func
def electrical_power(omega: wp.float32, p: MotorParams) -> wp.float32:
    """Electrical input power [W], eq. (3).

    P_elec = I_a^2 R_total + tau_load omega + (i_static + d_v omega) omega k_t
           = Joule loss + mechanical output + internal friction and iron loss.
    """
    i_a = armature_current(omega, p)
    return i_a * i_a * p.r_total + mechanical_power(omega, p) + (p.i_static + p.d_v * omega) * omega * p.k_t


@wp.kernel
def sanitize_throttle_kernel(
    raw: wp.array2d[wp.float32],
    throttle_out: wp.array2d[wp.float32],
    bad_count: wp.array[wp.int32],
):
    """Policy action -> throttle in [0, 1]; one thread per env.

    NaN and +-inf become 0, finite values are clamped to [0, 1]. ``bad_count[env]`` grows by one per entry that
    was non-finite or outside [0, 1] (0 and 1 themselves are fine), so a diverging policy shows in the logs
    while no non-finite value ever reaches the physics.

    Shapes: raw, throttle_out (N, 4); bad_count (N,), cumulative (zero it with ``bad_count.zero_()``).
    """
    env = wp.tid()
    n_bad = wp.int32(0)
    for i in range(NUM_ROTORS):
        u = raw[env, i]
        clean = wp.float32(0.0)
        if wp.isfinite(u):
            clean = wp.clamp(u, 0.0, 1.0)
            if clean != u:
                n_bad += 1
        else:
            n_bad += 1
        throttle_out[env, i] = clean
    if n_bad > 0:
        bad_count[env] = bad_count[env] + n_bad


@wp.kernel
def motor_substep_kernel(
    throttle: wp.array2d[wp.float32],
    omega_rad_s: wp.array2d[wp.float32],
    params: MotorParams,
    alpha: wp.float32,
    dt: wp.float32,
    thrust_n_out: wp.array2d[wp.float32],
    thrust_sum_n: wp.array2d[wp.float32],
    p_elec_sum_w: wp.array2d[wp.float32],
    p_mech_sum_w: wp.array2d[wp.float32],
    energy_j: wp.array[wp.float32],
):
    """Advance the four rotors of one env by one physics substep; one thread per env.

    Inputs: throttle (N, 4) in [0, 1] (sanitized), alpha = 1 - exp(-dt / tau_s), dt the substep [s].
    State (in/out): omega_rad_s (N, 4), rotor speeds [rad/s].
    Outputs: thrust_n_out (N, 4) [N], the thrust to apply during this substep, at the updated speed.
    Accumulators (+=): thrust_sum_n, p_elec_sum_w, p_mech_sum_w (N, 4) [N, W, W], summed over the substeps of a
    control step (zero them with ``zero_step_sums`` before the first substep, divide by the substep count for the
    step means); energy_j (N,) [J] += sum_i P_elec_i dt. One thread owns all four rotors of its env, so the energy
    sum needs no atomics and its summation order (hence the float32 result) is deterministic.
    """
    env = wp.tid()
    e_elec = wp.float32(0.0)
    for i in range(NUM_ROTORS):
        omega_cmd = omega_command(throttle[env, i], params.omega_max)
        omega = first_order_lag(omega_rad_s[env, i], omega_cmd, alpha)
        omega_rad_s[env, i] = omega

        thrust = rotor_thrust(omega, params)
        p_elec = electrical_power(omega, params)
        thrust_n_out[env, i] = thrust
        thrust_sum_n[env, i] = thrust_sum_n[env, i] + thrust
        p_elec_sum_w[env, i] = p_elec_sum_w[env, i] + p_elec
        p_mech_sum_w[env, i] = p_mech_sum_w[env, i] + mechanical_power(omega, params)
        e_elec += p_elec * dt
    energy_j[env] = energy_j[env] + e_elec


def sanitize_throttle(raw: wp.array, throttle_out: wp.array, bad_count: wp.array) -> None:
    """Launch ``sanitize_throttle_kernel`` over the N envs of ``raw`` (N, 4)."""
    wp.launch(
        sanitize_throttle_kernel,
        dim=raw.shape[0],
        inputs=[raw],
        outputs=[throttle_out, bad_count],
        device=raw.device,
    )


def motor_substep(
    throttle: wp.array,
    omega_rad_s: wp.array,
    params: MotorParams,
    alpha: float,
    dt: float,
    thrust_n_out: wp.array,
    thrust_sum_n: wp.array,
    p_elec_sum_w: wp.array,
    p_mech_sum_w: wp.array,
    energy_j: wp.array,
) -> None:
    """Launch ``motor_substep_kernel`` over the N envs of ``throttle`` (N, 4). See the kernel for the arrays."""
    wp.launch(
        motor_substep_kernel,
        dim=throttle.shape[0],
        inputs=[throttle, omega_rad_s, params, alpha, dt],
        outputs=[thrust_n_out, thrust_sum_n, p_elec_sum_w, p_mech_sum_w, energy_j],
        device=throttle.device,
    )


def zero_step_sums(*sums: wp.array) -> None:
    """Zero the per-control-step accumulators (``array.zero_()``), e.g. thrust_sum_n, p_elec_sum_w, p_mech_sum_w."""
    for s in sums:
        s.zero_()


# ---------------------------------------------------------------------------------- float64 NumPy references


def motor_power_from_omega(omega: np.ndarray | float, cfg: MotorConfig | None = None) -> dict[str, np.ndarray]:
    """Steady-state electromechanics of one rotor at speed ``omega`` [rad/s], float64, any shape.

    Returns a dict of arrays shaped like ``omega``: ``omega`` [rad/s], ``thrust`` [N], ``tau_load`` [N m],
    ``current`` I_a [A], ``p_elec``, ``p_mech``, ``p_waste`` [W], ``efficiency`` P_mech / P_elec [-] (0 where
    P_elec = 0), and ``v_terminal`` = k_t omega + I_a R_total [V], the average voltage the drive must apply
    (the model does not cap it at ``v_bat``).
    """
    cfg = cfg or MotorConfig()
    omega = np.asarray(omega, dtype=np.float64)
    if np.any(omega < 0.0):
        raise ValueError("omega must be non-negative")
    tau_load = cfg.k_m * omega**2
    loss_current = cfg.i_static + cfg.d_v * omega
    current = tau_load / cfg.k_t + loss_current
    p_mech = tau_load * omega
    p_elec = current**2 * cfg.r_total + p_mech + loss_current * omega * cfg.k_t
    efficiency = np.divide(p_mech, p_elec, out=np.zeros_like(p_elec), where=p_elec > 0.0)
    return {
        "omega": omega,
        "thrust": cfg.k_f * omega**2,
        "tau_load": tau_load,
        "current": current,
        "p_elec": p_elec,
        "p_mech": p_mech,
        "p_waste": p_elec - p_mech,
        "efficiency": efficiency,
        "v_terminal": cfg.k_t * omega + current * cfg.r_total,
    }


def motor_power(thrust_n: np.ndarray | float, cfg: MotorConfig | None = None) -> dict[str, np.ndarray]:
    """Steady-state electromechanics of one rotor producing ``thrust_n`` [N] (omega = sqrt(F / k_f)).

    Same keys as ``motor_power_from_omega``.
    """
    cfg = cfg or MotorConfig()
    thrust_n = np.asarray(thrust_n, dtype=np.float64)
    if np.any(thrust_n < 0.0):
        raise ValueError("thrust_n must be non-negative")
    return motor_power_from_omega(np.sqrt(thrust_n / cfg.k_f), cfg)


def sanitize_throttle_np(raw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Reference of ``sanitize_throttle_kernel``: raw (N, 4) -> (throttle (N, 4) float64, n_bad (N,) int)."""
    raw = np.asarray(raw, dtype=np.float64)
    finite = np.isfinite(raw)
    throttle = np.where(finite, np.clip(np.where(finite, raw, 0.0), 0.0, 1.0), 0.0)
    bad = ~finite | (raw < 0.0) | (raw > 1.0)
    return throttle, bad.sum(axis=-1)


def motor_substep_np(
    throttle: np.ndarray, omega_rad_s: np.ndarray, dt: float, cfg: MotorConfig | None = None
) -> dict[str, np.ndarray]:
    """Reference of one ``motor_substep_kernel`` step, float64.

    throttle, omega_rad_s: (N, 4). Returns ``motor_power_from_omega`` at the updated speed (key ``omega`` is the
    new state) plus ``energy_j`` (N,) = sum_i P_elec_i dt for this substep.
    """
    cfg = cfg or MotorConfig()
    omega_cmd = cfg.omega_max * np.sqrt(np.clip(np.asarray(throttle, dtype=np.float64), 0.0, 1.0))
    omega = np.asarray(omega_rad_s, dtype=np.float64)
    omega = omega + (omega_cmd - omega) * cfg.lag_alpha(dt)
    out = motor_power_from_omega(omega, cfg)
    out["energy_j"] = out["p_elec"].sum(axis=-1) * dt
    return out


def efficiency_peak(cfg: MotorConfig | None = None, tol_rad_s: float = 1e-6) -> dict[str, float]:
    """Rotor speed of maximum efficiency P_mech / P_elec on (0, omega_max], by golden-section search.

    eta(omega) rises from 0 (the static current dominates at low speed) and falls again where Joule loss
    (~omega^4) outgrows P_mech (~omega^3), so it is unimodal. Returns ``omega`` [rad/s], ``thrust`` [N],
    ``throttle`` [-] (= thrust / F_max) and ``efficiency`` [-] at the maximum.
    """
    cfg = cfg or MotorConfig()

    def eta(w: float) -> float:
        return float(motor_power_from_omega(w, cfg)["efficiency"])

    inv_phi = (math.sqrt(5.0) - 1.0) / 2.0
    lo, hi = 0.0, cfg.omega_max
    a, b = hi - inv_phi * (hi - lo), lo + inv_phi * (hi - lo)
    eta_a, eta_b = eta(a), eta(b)
    while hi - lo > tol_rad_s:
        if eta_a < eta_b:
            lo, a, eta_a = a, b, eta_b
            b = lo + inv_phi * (hi - lo)
            eta_b = eta(b)
        else:
            hi, b, eta_b = b, a, eta_a
            a = hi - inv_phi * (hi - lo)
            eta_a = eta(a)
    omega = 0.5 * (lo + hi)
    thrust = cfg.k_f * omega**2
    return {"omega": omega, "thrust": thrust, "throttle": thrust / cfg.f_max_n, "efficiency": eta(omega)}
