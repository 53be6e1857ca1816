"""The optimized throttle sequence replayed open loop in the main simulator: ``HopperSim`` (SolverMuJoCo, 1 kHz)
driven through the env's own motor kernel (``motor_substep_kernel``), hop after hop."""

from __future__ import annotations

import math

import numpy as np
import warp as wp

from hopnewton.metrics import euler_zyx
from hopnewton.motor import MotorConfig, motor_params, motor_substep_kernel
from hopnewton.optimal.kernels import RESIDUAL_NAMES
from hopnewton.optimal.problem import RESIDUAL_SCALES, STATE_SCALES, HopSolution, throttles
from hopnewton.optimal.tape import CONTROL_MS, MOTOR_DT_S
from hopnewton.sim import HopperSim, SimConfig


def apex_state(solution: HopSolution) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """joint_q (8,), joint_qd (7,) and the two rotor-pair speeds / omega_max at the start of the optimized hop."""
    n = solution.n_ctrl
    pitch, rate, vx, om_f, om_b = solution.x[2 * n :] * STATE_SCALES
    q = np.array([0.0, 0.0, solution.z_m, 0.0, math.sin(0.5 * pitch), 0.0, math.cos(0.5 * pitch), 0.0])
    qd = np.array([vx, 0.0, 0.0, 0.0, rate, 0.0, 0.0])
    return q, qd, np.array([om_f, om_b])


def hop_residual(q0, qd0, om0, q1, qd1, om1, period_s: float, vx_cmd: float, z_m: float) -> np.ndarray:
    """The tape's periodicity residuals (RESIDUAL_NAMES) between two apex-phase states, in NumPy."""
    pitch0 = euler_zyx(q0[3:7])[1]
    pitch1 = euler_zyx(q1[3:7])[1]
    return np.array(
        [
            q1[2] - z_m,
            qd1[2],
            qd1[0] - qd0[0],
            pitch1 - pitch0,
            qd1[4] - qd0[4],
            q1[7],
            qd1[6],
            om1[0] - om0[0],
            om1[1] - om0[1],
            (q1[0] - q0[0]) / period_s - vx_cmd,
        ]
    )


def replay(solution: HopSolution, hops: int = 3, device: str = "cpu", motor: MotorConfig | None = None) -> dict:
    """Run the throttle sequence ``hops`` times from the optimized apex state in ``HopperSim`` (MuJoCo).

    Returns per-millisecond traces (t_s, pos_w, pitch, lin_vel_w, leg_q, contact, thrust_n (sum), p_elec_w (sum))
    and per hop: mean power [W], the residuals against the start of that hop (RESIDUAL_NAMES), apex height [m].
    """
    motor = motor or MotorConfig()
    sim = HopperSim(1, device, SimConfig(), motor.yaw_torque_per_thrust)
    dev = sim.device
    q0, qd0, om0 = apex_state(solution)
    mask = wp.array([True], dtype=wp.bool, device=dev)
    sim.reset(
        mask, wp.array(q0[None].astype(np.float32), device=dev), wp.array(qd0[None].astype(np.float32), device=dev)
    )
    group = np.where(sim.asset.rotor_pos_b[:, 0] > 0.0, 0, 1)
    u = throttles(solution.x, solution.n_ctrl, group)
    omega = wp.array((om0[group] * motor.omega_max)[None].astype(np.float32), device=dev)
    throttle = wp.zeros((1, 4), dtype=float, device=dev)
    sums = [wp.zeros((1, 4), dtype=float, device=dev) for _ in range(3)]
    energy = wp.zeros(1, dtype=float, device=dev)
    params, alpha = motor_params(motor), motor.lag_alpha(MOTOR_DT_S)
    period = solution.period_s

    def motor_substep(_k: int) -> None:
        wp.launch(
            motor_substep_kernel,
            1,
            [throttle, omega, params, alpha, MOTOR_DT_S],
            [sim.rotor_thrust_n, *sums, energy],
            device=dev,
        )

    def snapshot() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        s = sim.state
        om = omega.numpy()[0] / motor.omega_max
        pair = np.array([om[group == 0].mean(), om[group == 1].mean()])
        return s.joint_q.numpy().astype(np.float64), s.joint_qd.numpy().astype(np.float64), pair

    trace = {k: [] for k in ("pos_w", "quat_w", "lin_vel_w", "leg_q", "contact", "thrust_n", "p_elec_w")}
    per_hop = []
    start = snapshot()
    for _ in range(hops):
        e0 = float(energy.numpy()[0])
        z_max = -math.inf
        fell = False
        for c in range(solution.n_ctrl):
            throttle.assign(u[c][None].astype(np.float32))
            for _k in range(CONTROL_MS):
                for a in sums:
                    a.zero_()
                motor_substep(_k)
                sim.substep()
                trace["pos_w"].append(sim.pos_w.numpy()[0].copy())
                trace["quat_w"].append(sim.quat_w.numpy()[0].copy())
                trace["lin_vel_w"].append(sim.lin_vel_w.numpy()[0].copy())
                trace["leg_q"].append(float(sim.leg_q.numpy()[0]))
                trace["contact"].append(int(sim.contact.numpy()[0]))
                trace["thrust_n"].append(float(sim.rotor_thrust_n.numpy().sum()))
                trace["p_elec_w"].append(float(sums[1].numpy().sum()))
                z_max = max(z_max, float(trace["pos_w"][-1][2]))
                fell = fell or _fell(trace["quat_w"][-1], float(trace["pos_w"][-1][2]))
        end = snapshot()
        residual = hop_residual(*start, *end, period, solution.vx_cmd_m_s, solution.z_m)
        per_hop.append(
            {
                "mean_power_w": (float(energy.numpy()[0]) - e0) / period,
                "residual": dict(zip(RESIDUAL_NAMES, residual.tolist(), strict=True)),
                "max_scaled_residual": float(np.max(np.abs(residual / RESIDUAL_SCALES))),
                "max_height_m": z_max,
                "fell": fell,
            }
        )
        start = end
    out = {k: np.asarray(v, np.float64) for k, v in trace.items()}
    out["t_s"] = np.arange(1, len(out["leg_q"]) + 1) * MOTOR_DT_S
    out["pitch"] = euler_zyx(out["quat_w"])[1]
    out["hops"] = per_hop
    return out


def _fell(quat_xyzw: np.ndarray, z_m: float, max_tilt_rad: float = 1.0, min_height_m: float = 0.025) -> bool:
    """The env's failure terminations (EnvConfig.max_tilt_rad, min_body_height_m) at one state."""
    r_zz = 1.0 - 2.0 * (float(quat_xyzw[0]) ** 2 + float(quat_xyzw[1]) ** 2)
    return bool(r_zz < math.cos(max_tilt_rad) or z_m < min_height_m)
