"""The main simulator hop by hop from apex to apex: ``HopperSim`` (SolverMuJoCo, 1 ms) through the env's own motor
kernel at the env's 10 ms control rate. A hop ends at its apex: the first millisecond of flight with v_z <= 0 after a
flight millisecond with v_z > 0 that followed the stance; the next hop's control steps start there. The closed-loop
check (``closed_loop.py``) runs on it; the open-loop replay (``replay.py``) keeps fixed hop boundaries at k T."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import warp as wp

from hopnewton.motor import MotorConfig, motor_params, motor_substep_kernel
from hopnewton.optimal.replay import _fell
from hopnewton.optimal.tape import CONTROL_MS, MOTOR_DT_S
from hopnewton.sim import HopperSim, SimConfig

TRACE_KEYS = ("pos_w", "pitch", "lin_vel_w", "leg_q", "foot_height_m", "contact", "thrust_n", "p_elec_w")
"""Per-millisecond traces of a hop: body position [m], pitch [rad], velocity [m/s], leg compression [m], foot height
above the ground [m], contact flag, total thrust [N], total electrical power [W]."""


class ApexHopper:
    """One hopper in ``HopperSim``; ``hop`` runs one hop from its current state (an apex) to the next apex."""

    def __init__(self, device: str = "cpu", motor: MotorConfig | None = None):
        self.motor = motor or MotorConfig()
        self.sim = HopperSim(1, device, SimConfig(), self.motor.yaw_torque_per_thrust)
        dev = self.sim.device
        self.group = np.where(self.sim.asset.rotor_pos_b[:, 0] > 0.0, 0, 1)
        self.side = np.sign(self.sim.asset.rotor_pos_b[:, 1])  # +1: left (+y), -1: right
        self.omega = wp.zeros((1, 4), dtype=float, device=dev)
        self.throttle = wp.zeros((1, 4), dtype=float, device=dev)
        self.sums = [wp.zeros((1, 4), dtype=float, device=dev) for _ in range(3)]
        self.energy = wp.zeros(1, dtype=float, device=dev)
        self.params, self.alpha = motor_params(self.motor), self.motor.lag_alpha(MOTOR_DT_S)

    def reset(self, joint_q: np.ndarray, joint_qd: np.ndarray, omega_pair: np.ndarray) -> None:
        """Set the body state (as ``HopperSim.reset`` takes it) and the rotor-pair speeds / omega_max (front, back)."""
        dev = self.sim.device
        mask = wp.array([True], dtype=wp.bool, device=dev)
        q = wp.array(np.asarray(joint_q, np.float32)[None], device=dev)
        qd = wp.array(np.asarray(joint_qd, np.float32)[None], device=dev)
        self.sim.reset(mask, q, qd)
        om = np.asarray(omega_pair, np.float64)[self.group] * self.motor.omega_max
        self.omega.assign(om[None].astype(np.float32))

    def state(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """joint_q (8,), joint_qd (7,) (float64) and the rotor-pair speeds / omega_max."""
        s = self.sim.state
        om = self.omega.numpy()[0] / self.motor.omega_max
        pair = np.array([om[self.group == 0].mean(), om[self.group == 1].mean()])
        return s.joint_q.numpy().astype(np.float64), s.joint_qd.numpy().astype(np.float64), pair

    def hop(self, throttle: Callable[[int, int | None, np.ndarray, np.ndarray], np.ndarray], max_steps: int) -> dict:
        """Control steps c = 0, 1, ... with the throttles ``throttle(c, c_touchdown, joint_q, joint_qd)`` (per rotor
        (4,), or per pair (2,: front, back); c_touchdown: the first control step after the one in which the foot
        touched down, None before), until the apex after the next stance (or ``max_steps``, or a fall). Returns the
        traces (TRACE_KEYS), ``duration_s``, ``energy_j``, ``apex`` (whether it ended at an apex), ``fell``, ``steps``,
        ``touchdown_step``."""
        sim, dev = self.sim, self.sim.device
        trace = {k: [] for k in TRACE_KEYS}
        e0 = float(self.energy.numpy()[0])
        stance_seen, lifted, fell, apex, ms, c_td = False, False, False, False, 0, None
        for c in range(max_steps):
            q, qd, _ = self.state()
            if stance_seen and c_td is None:
                c_td = c
            u = np.clip(np.asarray(throttle(c, c_td, q, qd), np.float64), 0.0, 1.0)
            u = u if u.shape == (4,) else u[self.group]  # per rotor, or per pair (front, back)
            self.throttle.assign(u[None].astype(np.float32))
            for _k in range(CONTROL_MS):
                for a in self.sums:
                    a.zero_()
                wp.launch(
                    motor_substep_kernel,
                    1,
                    [self.throttle, self.omega, self.params, self.alpha, MOTOR_DT_S],
                    [sim.rotor_thrust_n, *self.sums, self.energy],
                    device=dev,
                )
                sim.substep()
                ms += 1
                pos, quat, vel = sim.pos_w.numpy()[0], sim.quat_w.numpy()[0], sim.lin_vel_w.numpy()[0]
                contact = int(sim.contact.numpy()[0])
                trace["pos_w"].append(pos.copy())
                trace["pitch"].append(math.asin(max(-1.0, min(1.0, 2.0 * (quat[3] * quat[1] - quat[2] * quat[0])))))
                trace["lin_vel_w"].append(vel.copy())
                trace["leg_q"].append(float(sim.leg_q.numpy()[0]))
                trace["foot_height_m"].append(float(sim.foot_height.numpy()[0]))
                trace["contact"].append(contact)
                trace["thrust_n"].append(float(sim.rotor_thrust_n.numpy().sum()))
                trace["p_elec_w"].append(float(self.sums[1].numpy().sum()))
                stance_seen = stance_seen or contact > 0
                rising = stance_seen and contact == 0 and vel[2] > 0.0  # in flight after the stance (a bouncing foot
                fell = fell or _fell(quat, float(pos[2]))  # at touchdown leaves the ground with v_z < 0)
                if (lifted and contact == 0 and vel[2] <= 0.0) or fell:
                    apex = not fell
                    break
                lifted = lifted or rising
            if apex or fell:
                break
        out = {k: np.asarray(v, np.float64) for k, v in trace.items()}
        out.update(
            duration_s=ms * MOTOR_DT_S,
            energy_j=float(self.energy.numpy()[0]) - e0,
            apex=apex,
            fell=fell,
            steps=c + 1,
            touchdown_step=c_td,
        )
        return out
