"""The main simulator hop by hop from apex to apex: ``HopperSim`` (SolverMuJoCo, 1 ms) through the env's own motor
kernel at the env's 10 ms control rate. A hop ends at its apex: the first millisecond of flight with v_z <= 0 after a
flight millisecond with v_z > 0 that followed the stance; the next hop's control steps start there. The closed-loop
check (``closed_loop.py``) runs on it; the open-loop replay (``replay.py``) keeps fixed hop boundaries at k T."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import warp as wp

from hopnewton.metrics import euler_zyx
from hopnewton.motor import MotorConfig, motor_params, motor_substep_kernel
from hopnewton.optimal.tape import CONTROL_MS, MOTOR_DT_S
from hopnewton.sim import HopperSim, SimConfig

TRACE_KEYS = ("pos_w", "quat_w", "lin_vel_w", "leg_q", "foot_height_m", "contact", "thrust_n", "p_elec_w")
"""Per-millisecond traces (``ApexHopper.substep``): body position [m], orientation (x, y, z, w), velocity [m/s], leg
compression [m], foot height above the ground [m], contact flag, total thrust [N], total electrical power [W]."""


def start_state(s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """joint_q, joint_qd of a planar apex state s = (pitch, pitch rate, v_x, z), leg at rest, at x = 0."""
    pitch, rate, vx, z = s[:4]
    q = np.array([0.0, 0.0, z, 0.0, math.sin(0.5 * pitch), 0.0, math.cos(0.5 * pitch), 0.0])
    qd = np.array([vx, 0.0, 0.0, 0.0, rate, 0.0, 0.0])
    return q, qd


def traces(trace: dict) -> dict:
    """The per-millisecond lists of ``ApexHopper.substep`` as arrays, with the pitch [rad] and the time [s]."""
    out = {k: np.asarray(v, np.float64) for k, v in trace.items()}
    out["pitch"] = euler_zyx(out["quat_w"])[1]
    out["t_s"] = np.arange(1, len(out["leg_q"]) + 1) * MOTOR_DT_S
    return out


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

    def set_throttle(self, u: np.ndarray) -> None:
        """The per-rotor throttles (4,) of the next control step."""
        self.throttle.assign(np.asarray(u, np.float32)[None])

    def substep(self, trace: dict) -> tuple[np.ndarray, np.ndarray, int, bool]:
        """One millisecond: the env's motor kernel, then the simulator. Appends the state to ``trace`` (TRACE_KEYS)
        and returns the body position, velocity, contact flag and whether the state is a fall."""
        sim = self.sim
        for a in self.sums:
            a.zero_()
        wp.launch(
            motor_substep_kernel,
            1,
            [self.throttle, self.omega, self.params, self.alpha, MOTOR_DT_S],
            [sim.rotor_thrust_n, *self.sums, self.energy],
            device=sim.device,
        )
        sim.substep()
        pos, quat, vel = sim.pos_w.numpy()[0].copy(), sim.quat_w.numpy()[0].copy(), sim.lin_vel_w.numpy()[0].copy()
        contact = int(sim.contact.numpy()[0])
        for key, value in (
            ("pos_w", pos),
            ("quat_w", quat),
            ("lin_vel_w", vel),
            ("leg_q", float(sim.leg_q.numpy()[0])),
            ("foot_height_m", float(sim.foot_height.numpy()[0])),
            ("contact", contact),
            ("thrust_n", float(sim.rotor_thrust_n.numpy().sum())),
            ("p_elec_w", float(self.sums[1].numpy().sum())),
        ):
            trace.setdefault(key, []).append(value)
        return pos, vel, contact, _fell(quat, float(pos[2]))

    def energy_j(self) -> float:
        """The electrical energy drawn since the hopper was made [J]."""
        return float(self.energy.numpy()[0])

    def hop(self, throttle: Callable[[int, int | None, np.ndarray, np.ndarray], np.ndarray], max_steps: int) -> dict:
        """Control steps c = 0, 1, ... with the throttles ``throttle(c, c_touchdown, joint_q, joint_qd)`` (per rotor
        (4,), or per pair (2,: front, back); c_touchdown: the first control step after the one in which the foot
        touched down, None before), until the apex after the next stance (or ``max_steps``, or a fall). Returns the
        traces (``traces``), ``duration_s``, ``energy_j``, ``apex`` (whether it ended at an apex), ``fell``, ``steps``,
        ``touchdown_step``."""
        trace = {}
        e0 = self.energy_j()
        stance_seen, lifted, fell, apex, ms, c_td = False, False, False, False, 0, None
        for c in range(max_steps):
            q, qd, _ = self.state()
            if stance_seen and c_td is None:
                c_td = c
            u = np.clip(np.asarray(throttle(c, c_td, q, qd), np.float64), 0.0, 1.0)
            self.set_throttle(u if u.shape == (4,) else u[self.group])  # per rotor, or per pair (front, back)
            for _k in range(CONTROL_MS):
                _pos, vel, contact, fell_now = self.substep(trace)
                ms += 1
                stance_seen = stance_seen or contact > 0
                rising = stance_seen and contact == 0 and vel[2] > 0.0  # in flight after the stance (a bouncing foot
                fell = fell or fell_now  # at touchdown leaves the ground with v_z < 0)
                if (lifted and contact == 0 and vel[2] <= 0.0) or fell:
                    apex = not fell
                    break
                lifted = lifted or rising
            if apex or fell:
                break
        out = traces(trace)
        out.update(
            duration_s=ms * MOTOR_DT_S,
            energy_j=self.energy_j() - e0,
            apex=apex,
            fell=fell,
            steps=c + 1,
            touchdown_step=c_td,
        )
        return out


def _fell(quat_xyzw: np.ndarray, z_m: float, max_tilt_rad: float = 1.0, min_height_m: float = 0.025) -> bool:
    """The env's failure terminations (EnvConfig.max_tilt_rad, min_body_height_m) at one state."""
    r_zz = 1.0 - 2.0 * (float(quat_xyzw[0]) ** 2 + float(quat_xyzw[1]) ** 2)
    return bool(r_zz < math.cos(max_tilt_rad) or z_m < min_height_m)
