"""The main simulator hop by hop from apex to apex: ``HopperSim`` (SolverMuJoCo, 1 ms) through the env's own motor
kernel at the env's 10 ms control rate. A hop ends at its apex: the first millisecond of flight with v_z <= 0 after a
flight millisecond with v_z > 0 that followed the stance; the next hop's control steps start there. The closed loop
(studies/optimal/closed_loop.py) runs on it; the open-loop replay (``replay.py``) keeps fixed hop boundaries at k T."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import warp as wp

from hopnewton.physics.motor import MotorConfig, motor_params, motor_substep_kernel
from hopnewton.physics.rotations import euler_zyx, quat_to_matrix
from hopnewton.physics.sim import HopperSim, SimConfig
from hopnewton.tools.optimal.tape import CONTROL_MS, MOTOR_DT_S

TRACE_KEYS = ("pos_w", "quat_w", "lin_vel_w", "leg_q", "foot_height_m", "contact", "thrust_n", "p_elec_w")
"""Per-millisecond traces (``ApexHopper.substep``): body position [m], orientation (x, y, z, w), velocity [m/s], leg
compression [m], foot height above the ground [m], contact flag, total thrust [N], total electrical power [W]."""


def start_state(s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """joint_q, joint_qd of a planar apex state s = (pitch, pitch rate, v_x, z[, v_z]), leg at rest, at x = 0 (v_z 0
    unless given: a hop ends in the first millisecond past its apex, with v_z in (-g 1 ms, 0])."""
    pitch, rate, vx, z = s[:4]
    q = np.array([0.0, 0.0, z, 0.0, math.sin(0.5 * pitch), 0.0, math.cos(0.5 * pitch), 0.0])
    qd = np.array([vx, 0.0, float(s[4]) if len(s) > 4 else 0.0, 0.0, rate, 0.0, 0.0])
    return q, qd


def traces(trace: dict) -> dict:
    """The per-millisecond lists of ``ApexHopper.substep`` as arrays, with the pitch [rad] and the time [s]."""
    out = {k: np.asarray(v, np.float64) for k, v in trace.items()}
    out["pitch"] = euler_zyx(out["quat_w"])[1]
    out["t_s"] = np.arange(1, len(out["leg_q"]) + 1) * MOTOR_DT_S
    return out


class ApexHopper:
    """``num_envs`` hoppers in one ``HopperSim``; ``hop`` runs the first from its current state (an apex) to the next
    apex, ``hop_batch`` all of them, each with its own throttles (independent MuJoCo worlds, one launch per kernel:
    on the CPU, where the launches dominate, n hops cost about as much as one)."""

    def __init__(self, device: str = "cpu", motor: MotorConfig | None = None, num_envs: int = 1):
        self.motor = motor or MotorConfig()
        self.n = int(num_envs)
        self.sim = HopperSim(self.n, device, SimConfig(), self.motor.yaw_torque_per_thrust)
        dev = self.sim.device
        self.group = np.where(self.sim.asset.rotor_pos_b[:, 0] > 0.0, 0, 1)
        self.side = np.sign(self.sim.asset.rotor_pos_b[:, 1])  # +1: left (+y), -1: right
        self.omega = wp.zeros((self.n, 4), dtype=float, device=dev)
        self.throttle = wp.zeros((self.n, 4), dtype=float, device=dev)
        self.sums = [wp.zeros((self.n, 4), dtype=float, device=dev) for _ in range(3)]
        self.energy = wp.zeros(self.n, dtype=float, device=dev)
        self.params, self.alpha = motor_params(self.motor), self.motor.lag_alpha(MOTOR_DT_S)

    def reset(self, joint_q: np.ndarray, joint_qd: np.ndarray, omega_pair: np.ndarray) -> None:
        """Set the body states (as ``HopperSim.reset`` takes them: (8,) and (7,), or one row per env) and the
        rotor-pair speeds / omega_max (front, back: (2,) or (num_envs, 2)); a single state goes to every env."""
        dev, n = self.sim.device, self.n
        mask = wp.array(np.ones(n, bool), dtype=wp.bool, device=dev)
        q = wp.array(np.broadcast_to(np.asarray(joint_q, np.float32), (n, 8)).copy(), device=dev)
        qd = wp.array(np.broadcast_to(np.asarray(joint_qd, np.float32), (n, 7)).copy(), device=dev)
        self.sim.reset(mask, q, qd)
        om = np.broadcast_to(np.asarray(omega_pair, np.float64), (n, 2))[:, self.group] * self.motor.omega_max
        self.omega.assign(om.astype(np.float32))

    def state(self, env: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """joint_q (8,), joint_qd (7,) (float64) and the rotor-pair speeds / omega_max of one env."""
        s = self.sim.state
        om = self.omega.numpy()[env] / self.motor.omega_max
        pair = np.array([om[self.group == 0].mean(), om[self.group == 1].mean()])
        q = s.joint_q.numpy().reshape(self.n, -1)[env].astype(np.float64)
        return q, s.joint_qd.numpy().reshape(self.n, -1)[env].astype(np.float64), pair

    def set_throttle(self, u: np.ndarray) -> None:
        """The per-rotor throttles (4,) of the next control step (every env), or (num_envs, 4)."""
        self.throttle.assign(np.broadcast_to(np.asarray(u, np.float32), (self.n, 4)).copy())

    def advance(self) -> None:
        """One millisecond of every env: the env's motor kernel, then the simulator."""
        sim = self.sim
        for a in self.sums:
            a.zero_()
        wp.launch(
            motor_substep_kernel,
            self.n,
            [self.throttle, self.omega, self.params, self.alpha, MOTOR_DT_S],
            [sim.rotor_thrust_n, *self.sums, self.energy],
            device=sim.device,
        )
        sim.substep()

    def substep(self, trace: dict) -> tuple[np.ndarray, np.ndarray, int, bool]:
        """One millisecond (``advance``). Appends the first env's state to ``trace`` (TRACE_KEYS) and returns its body
        position, velocity, contact flag and whether the state is a fall."""
        self.advance()
        sim = self.sim
        pos, quat, vel = sim.pos_w.numpy()[0].copy(), sim.quat_w.numpy()[0].copy(), sim.lin_vel_w.numpy()[0].copy()
        contact = int(sim.contact.numpy()[0])
        for key, value in (
            ("pos_w", pos),
            ("quat_w", quat),
            ("lin_vel_w", vel),
            ("leg_q", float(sim.leg_q.numpy()[0])),
            ("foot_height_m", float(sim.foot_height.numpy()[0])),
            ("contact", contact),
            ("thrust_n", float(sim.rotor_thrust_n.numpy()[0].sum())),
            ("p_elec_w", float(self.sums[1].numpy()[0].sum())),
        ):
            trace.setdefault(key, []).append(value)
        return pos, vel, contact, _fell(quat, float(pos[2]))

    def energy_j(self) -> float:
        """The electrical energy the first env has drawn since the hopper was made [J]."""
        return float(self.energy.numpy()[0])

    def hop(self, throttle: Callable, max_steps: int) -> dict:
        """Control steps c = 0, 1, ... with the throttles ``throttle(c, touchdown, joint_q, joint_qd)`` (per rotor
        (4,), or per pair (2,: front, back); touchdown: the millisecond since the apex at which the foot touched down,
        in control steps (a float), passed from the control step after that one on, None before), until the apex
        after the next stance (or ``max_steps``, or a fall). Returns the traces (``traces``), ``duration_s``,
        ``energy_j``, ``apex`` (whether it ended at an apex), ``fell``, ``steps``, ``touchdown_step`` (the first
        control step after the touchdown)."""
        trace = {}
        e0 = self.energy_j()
        stance_seen, lifted, fell, apex, ms, c_td, td = False, False, False, False, 0, None, None
        for c in range(max_steps):
            q, qd, _ = self.state()
            if stance_seen and c_td is None:
                c_td = c
            u = np.clip(np.asarray(throttle(c, td if c_td is not None else None, q, qd), np.float64), 0.0, 1.0)
            self.set_throttle(u if u.shape == (4,) else u[self.group])  # per rotor, or per pair (front, back)
            for _k in range(CONTROL_MS):
                _pos, vel, contact, fell_now = self.substep(trace)
                if contact > 0 and td is None:
                    td = ms / CONTROL_MS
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

    def hop_batch(self, throttles: list[Callable], max_steps: int, leg_mark_m: float = math.inf) -> list[dict]:
        """``hop`` for every env at once, env i with ``throttles[i]`` (same contract), without the traces: per env
        its end state ``q``, ``qd``, ``omega_pair`` (at its apex, or where it stopped), ``duration_s``, ``energy_j``,
        ``apex``, ``fell``, ``touchdown`` (ms since the apex / CONTROL_MS), ``max_leg_q_m``, ``min_z_m``,
        ``max_z_m``, ``leg_qd_at_mark`` (the compression speed [m/s] when the leg first passes ``leg_mark_m``, 0 if it
        never does), ``arrival_ms`` (when the foot first reaches the ground, linearly interpolated between the
        milliseconds, in ms since the hop's start: its fractional part is the touchdown's phase in MuJoCo's 1 ms
        step, on which the impact depends). An env that has ended idles (zero throttle) until the last one ends."""
        n, sim = self.n, self.sim
        if len(throttles) != n:
            raise ValueError(f"hop_batch needs one throttle function per env ({n}), got {len(throttles)}")
        e0 = self.energy.numpy().astype(np.float64)
        stance, lifted, done = np.zeros(n, bool), np.zeros(n, bool), np.zeros(n, bool)
        td = [None] * n
        ms, out = 0, [{} for _ in range(n)]
        leg_max, z_min, z_max = np.full(n, -np.inf), np.full(n, np.inf), np.full(n, -np.inf)
        at_mark, arrival = np.zeros(n), np.full(n, np.nan)
        foot_prev = sim.foot_height.numpy().astype(np.float64)
        for c in range(max_steps):
            q_all = sim.state.joint_q.numpy().reshape(n, -1).astype(np.float64)
            qd_all = sim.state.joint_qd.numpy().reshape(n, -1).astype(np.float64)
            u = np.zeros((n, 4))
            for i in np.flatnonzero(~done):
                ui = np.clip(np.asarray(throttles[i](c, td[i] if stance[i] else None, q_all[i], qd_all[i])), 0.0, 1.0)
                u[i] = ui if ui.shape == (4,) else ui[self.group]
            self.set_throttle(u)
            for _k in range(CONTROL_MS):
                self.advance()
                pos, vel, quat = sim.pos_w.numpy(), sim.lin_vel_w.numpy(), sim.quat_w.numpy()
                contact, leg, leg_qd = sim.contact.numpy(), sim.leg_q.numpy(), sim.leg_qd.numpy()
                foot = sim.foot_height.numpy().astype(np.float64)
                ms += 1
                ended = []
                for i in np.flatnonzero(~done):
                    if contact[i] > 0 and td[i] is None:
                        td[i] = (ms - 1) / CONTROL_MS
                    if np.isnan(arrival[i]) and foot[i] <= 0.0 < foot_prev[i]:  # the foot reaches the ground
                        arrival[i] = ms - 1 + foot_prev[i] / (foot_prev[i] - foot[i])
                    stance[i] = stance[i] or contact[i] > 0
                    if leg[i] >= leg_mark_m and leg_max[i] < leg_mark_m:
                        at_mark[i] = float(leg_qd[i])
                    leg_max[i], z_min[i], z_max[i] = (
                        max(leg_max[i], leg[i]),
                        min(z_min[i], pos[i, 2]),
                        max(z_max[i], pos[i, 2]),
                    )
                    fell = _fell(quat[i], float(pos[i, 2]))
                    if (lifted[i] and contact[i] == 0 and vel[i, 2] <= 0.0) or fell:
                        out[i].update(apex=not fell, fell=fell, duration_s=ms * MOTOR_DT_S)
                        ended.append(i)
                    lifted[i] = lifted[i] or (stance[i] and contact[i] == 0 and vel[i, 2] > 0.0)
                foot_prev = foot
                if ended:
                    self._end(out, ended, e0)
                    done[ended] = True
                if done.all():
                    break
            if done.all():
                break
        rest = list(np.flatnonzero(~done))
        for i in rest:
            out[i].update(apex=False, fell=False, duration_s=ms * MOTOR_DT_S)
        self._end(out, rest, e0)
        for i in range(n):
            out[i].update(
                leg_qd_at_mark=float(at_mark[i]),
                arrival_ms=float(arrival[i]),
                touchdown=td[i],
                max_leg_q_m=float(leg_max[i]),
                min_z_m=float(z_min[i]),
                max_z_m=float(z_max[i]),
            )
        return out

    def _end(self, out: list[dict], envs, e0: np.ndarray) -> None:
        """Record the end state and energy of the envs ``envs`` now (``hop_batch``)."""
        energy = self.energy.numpy()
        for i in envs:
            q, qd, om = self.state(int(i))
            out[i].update(q=q, qd=qd, omega_pair=om, energy_j=float(energy[i]) - float(e0[i]))


def _fell(quat_xyzw: np.ndarray, z_m: float, max_tilt_rad: float = 1.0, min_height_m: float = 0.025) -> bool:
    """The env's failure terminations (EnvConfig.max_tilt_rad, min_body_height_m) at one state."""
    r_zz = float(quat_to_matrix(quat_xyzw)[2, 2])
    return bool(r_zz < math.cos(max_tilt_rad) or z_m < min_height_m)
