"""The optimized throttle sequence replayed open loop in the main simulator: ``HopperSim`` (SolverMuJoCo, 1 kHz)
driven through the env's own motor kernel (``apex_hops.ApexHopper``), hop after hop, with fixed hop boundaries at
k T."""

from __future__ import annotations

import math

import numpy as np

from hopnewton.physics.motor import MotorConfig
from hopnewton.physics.rotations import euler_zyx
from hopnewton.tools.optimal.apex_hops import ApexHopper, start_state, traces
from hopnewton.tools.optimal.kernels import RESIDUAL_NAMES
from hopnewton.tools.optimal.problem import RESIDUAL_SCALES, STATE_SCALES, HopSolution, throttles
from hopnewton.tools.optimal.tape import CONTROL_MS


def apex_state(solution: HopSolution) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """joint_q (8,), joint_qd (7,) and the two rotor-pair speeds / omega_max at the start of the optimized hop."""
    pitch, rate, vx, om_f, om_b = solution.x[2 * solution.n_ctrl :] * STATE_SCALES
    q, qd = start_state(np.array([pitch, rate, vx, solution.z_m]))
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

    Returns per-millisecond traces (``apex_hops.traces``: t_s, pos_w, quat_w, pitch, lin_vel_w, leg_q, contact,
    thrust_n (sum), p_elec_w (sum), ...) and per hop: mean power [W], the residuals against the start of that hop
    (RESIDUAL_NAMES), apex height [m].
    """
    hopper = ApexHopper(device, motor)
    hopper.reset(*apex_state(solution))
    u = throttles(solution.x, solution.n_ctrl, hopper.group)
    period = solution.period_s
    trace, per_hop = {}, []
    start = hopper.state()
    for _ in range(hops):
        e0 = hopper.energy_j()
        z_max = -math.inf
        fell = False
        for c in range(solution.n_ctrl):
            hopper.set_throttle(u[c])
            for _k in range(CONTROL_MS):
                pos, _vel, _contact, fell_now = hopper.substep(trace)
                z_max = max(z_max, float(pos[2]))
                fell = fell or fell_now
        end = hopper.state()
        residual = hop_residual(*start, *end, period, solution.vx_cmd_m_s, solution.z_m)
        per_hop.append(
            {
                "mean_power_w": (hopper.energy_j() - e0) / period,
                "residual": dict(zip(RESIDUAL_NAMES, residual.tolist(), strict=True)),
                "max_scaled_residual": float(np.max(np.abs(residual / RESIDUAL_SCALES))),
                "max_height_m": z_max,
                "fell": fell,
            }
        )
        start = end
    out = traces(trace)
    out["hops"] = per_hop
    return out
