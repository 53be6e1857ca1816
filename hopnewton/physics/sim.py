"""Batched hopper physics: Newton + SolverMuJoCo (mujoco_warp) on "cpu" or "cuda:K", one code path.

One control step (10 ms) is ``substeps`` physics steps (1 ms each). Each substep: optional
callbacks (the motor model writes :attr:`HopperSim.rotor_thrust_n`), the rotor wrench kernel,
``solver.step``, and the readout kernel that refreshes the per-env arrays and contact events.
Nothing in a step reads back to the host, so the whole control step can be captured as a graph
(:class:`hopnewton.physics.graph.CapturedStep`).

Per-env readouts (device arrays, length ``num_envs``):
    pos_w (vec3, m), quat_w (quat xyzw, body->world), lin_vel_w / ang_vel_w (vec3, m/s, rad/s,
    world frame), lin_vel_b / ang_vel_b (vec3, body frame), leg_q (m, compression, 0 = rest
    length), leg_qd (m/s), foot_height (m, lowest point of the foot sphere above the ground),
    contact (int32 0/1, with hysteresis), touchdown / liftoff (int32 0/1: the event happened
    during the last control step).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import warp as wp

from hopnewton import DEFAULT_ASSET
from hopnewton.physics.asset import BODIES_PER_WORLD, HopperAsset, build_model, read_asset

COORDS_PER_WORLD = 8  # free joint (7) + leg (1)
DOFS_PER_WORLD = 7  # free joint (6) + leg (1)


@dataclass
class SimConfig:
    """Physics settings. The solver fields are passed to ``SolverMuJoCo``; None keeps its default."""

    asset: Path = DEFAULT_ASSET
    """USD file of the hopper."""
    physics_dt_s: float = 1.0e-3
    """Physics step [s] (the paper: 1 kHz)."""
    substeps: int = 10
    """Physics steps per control step (the paper: 100 Hz control). Must be even (state ping-pong)."""
    contact_on_m: float = 1.0e-3
    """Foot contact starts when the foot's lowest point is below this height [m]."""
    contact_off_m: float = 3.0e-3
    """...and ends when it rises above this one (hysteresis against the impact chatter)."""
    solver_options: dict = field(default_factory=dict)
    """Extra keyword arguments for ``SolverMuJoCo`` (iterations, ls_iterations, cone, integrator, ...)."""

    def __post_init__(self):
        # a physics step beyond 50 ms is no longer a simulation of this hopper (its stance lasts ~0.1 s)
        if not 0.0 < self.physics_dt_s <= 0.05:
            raise ValueError(f"physics_dt_s must be in (0, 0.05] s, got {self.physics_dt_s}")
        if self.substeps <= 0 or self.substeps % 2:
            raise ValueError(f"substeps must be a positive even number, got {self.substeps}")
        if not (math.isfinite(self.contact_off_m) and 0.0 <= self.contact_on_m <= self.contact_off_m):
            raise ValueError("need 0 <= contact_on_m <= contact_off_m, both finite")

    @property
    def control_dt_s(self) -> float:
        return self.physics_dt_s * self.substeps


@wp.func
def rotor_wrench(
    rot: wp.quat, com_w: wp.vec3, body_pos_w: wp.vec3, rotor_pos_b: wp.vec3, spin: float, thrust_n: float, k_yaw: float
):
    """World-frame (force [N], torque about the COM [N m]) of one rotor.

    Thrust acts along z_body at the rotor hub; the reaction torque of the propeller drag is
    ``-spin * k_yaw * thrust`` about z_body, with k_yaw = K_m / K_f [m] (since tau = K_m w^2 and
    F = K_f w^2).
    """
    z_w = wp.quat_rotate(rot, wp.vec3(0.0, 0.0, 1.0))
    force = z_w * thrust_n
    arm = body_pos_w + wp.quat_rotate(rot, rotor_pos_b) - com_w
    torque = wp.cross(arm, force) - z_w * (spin * k_yaw * thrust_n)
    return force, torque


@wp.kernel
def rotor_wrench_kernel(
    body_q: wp.array[wp.transform],
    body_com: wp.array[wp.vec3],
    thrust_n: wp.array2d[float],
    rotor_pos_b: wp.array[wp.vec3],
    rotor_spin: wp.array[float],
    k_yaw: float,
    body_f: wp.array[wp.spatial_vector],
):
    """Sum the four rotor wrenches of each env onto its body (foot wrenches stay zero)."""
    env = wp.tid()
    b = env * BODIES_PER_WORLD
    tf = body_q[b]
    rot = wp.transform_get_rotation(tf)
    pos = wp.transform_get_translation(tf)
    com_w = wp.transform_point(tf, body_com[b])
    force = wp.vec3(0.0)
    torque = wp.vec3(0.0)
    for i in range(4):
        f, t = rotor_wrench(rot, com_w, pos, rotor_pos_b[i], rotor_spin[i], thrust_n[env, i], k_yaw)
        force += f
        torque += t
    body_f[b] = wp.spatial_vector(force, torque)


@wp.kernel
def readout_kernel(
    body_q: wp.array[wp.transform],
    body_qd: wp.array[wp.spatial_vector],
    joint_q: wp.array[float],
    joint_qd: wp.array[float],
    foot_radius: float,
    contact_on: float,
    contact_off: float,
    pos_w: wp.array[wp.vec3],
    quat_w: wp.array[wp.quat],
    lin_vel_w: wp.array[wp.vec3],
    ang_vel_w: wp.array[wp.vec3],
    lin_vel_b: wp.array[wp.vec3],
    ang_vel_b: wp.array[wp.vec3],
    leg_q: wp.array[float],
    leg_qd: wp.array[float],
    foot_height: wp.array[float],
    contact: wp.array[wp.int32],
    touchdown: wp.array[wp.int32],
    liftoff: wp.array[wp.int32],
):
    """Per-env state readout and contact events (events are OR-ed over the substeps of a step)."""
    env = wp.tid()
    b = env * BODIES_PER_WORLD
    tf = body_q[b]
    rot = wp.transform_get_rotation(tf)
    v = wp.spatial_top(body_qd[b])
    w = wp.spatial_bottom(body_qd[b])
    pos_w[env] = wp.transform_get_translation(tf)
    quat_w[env] = rot
    lin_vel_w[env] = v
    ang_vel_w[env] = w
    lin_vel_b[env] = wp.quat_rotate_inv(rot, v)
    ang_vel_b[env] = wp.quat_rotate_inv(rot, w)
    leg_q[env] = joint_q[env * COORDS_PER_WORLD + COORDS_PER_WORLD - 1]
    leg_qd[env] = joint_qd[env * DOFS_PER_WORLD + DOFS_PER_WORLD - 1]
    h = wp.transform_get_translation(body_q[b + 1])[2] - foot_radius
    foot_height[env] = h
    was = contact[env]
    now = was
    if was == 0 and h < contact_on:
        now = 1
        touchdown[env] = 1
    elif was == 1 and h > contact_off:
        now = 0
        liftoff[env] = 1
    contact[env] = now


@wp.kernel
def reset_contact_kernel(
    mask: wp.array[wp.bool],
    foot_height: wp.array[float],
    contact_on: float,
    contact: wp.array[wp.int32],
    touchdown: wp.array[wp.int32],
    liftoff: wp.array[wp.int32],
):
    env = wp.tid()
    if mask[env]:
        c = wp.int32(0)
        if foot_height[env] < contact_on:
            c = wp.int32(1)
        contact[env] = c
        touchdown[env] = 0
        liftoff[env] = 0


@wp.kernel
def write_joint_state_kernel(
    mask: wp.array[wp.bool],
    new_q: wp.array2d[float],
    new_qd: wp.array2d[float],
    joint_q: wp.array[float],
    joint_qd: wp.array[float],
    world_mask: wp.array[wp.bool],
):
    """Copy the new joint state of masked envs into the (flat) Newton joint arrays."""
    env = wp.tid()
    world_mask[env] = mask[env]
    if mask[env]:
        for k in range(COORDS_PER_WORLD):
            joint_q[env * COORDS_PER_WORLD + k] = new_q[env, k]
        for k in range(DOFS_PER_WORLD):
            joint_qd[env * DOFS_PER_WORLD + k] = new_qd[env, k]


class HopperSim:
    """``num_envs`` hoppers in separate worlds on one device.

    Inputs written in place by the caller: :attr:`rotor_thrust_n` (num_envs, 4) [N], one column
    per rotor in the asset's ``hopnewton:rotorIndex`` order.
    """

    def __init__(
        self,
        num_envs: int,
        device: str = "cpu",
        config: SimConfig | None = None,
        yaw_torque_per_thrust_m: float | None = None,
    ):
        import newton

        self.config = config or SimConfig()
        self.num_envs = int(num_envs)
        self.device = wp.get_device(device)
        self.asset: HopperAsset = read_asset(self.config.asset)
        self.model = build_model(self.asset, self.num_envs, str(self.device))
        self.solver = newton.solvers.SolverMuJoCo(self.model, **self.config.solver_options)
        self.state_0 = self.model.state()
        self.state_1 = self.model.state()
        self.control = self.model.control()
        if yaw_torque_per_thrust_m is None:  # K_m / K_f of the default motor (Table I)
            from hopnewton.physics.motor import MotorConfig

            yaw_torque_per_thrust_m = MotorConfig().yaw_torque_per_thrust
        self.yaw_torque_per_thrust_m = float(yaw_torque_per_thrust_m)
        n, dev = self.num_envs, self.device
        self.rotor_pos_b = wp.array(self.asset.rotor_pos_b.astype(np.float32), dtype=wp.vec3, device=dev)
        self.rotor_spin = wp.array(self.asset.rotor_spin.astype(np.float32), dtype=float, device=dev)
        self.rotor_thrust_n = wp.zeros((n, 4), dtype=float, device=dev)
        self.pos_w = wp.zeros(n, dtype=wp.vec3, device=dev)
        self.quat_w = wp.zeros(n, dtype=wp.quat, device=dev)
        self.lin_vel_w = wp.zeros(n, dtype=wp.vec3, device=dev)
        self.ang_vel_w = wp.zeros(n, dtype=wp.vec3, device=dev)
        self.lin_vel_b = wp.zeros(n, dtype=wp.vec3, device=dev)
        self.ang_vel_b = wp.zeros(n, dtype=wp.vec3, device=dev)
        self.leg_q = wp.zeros(n, dtype=float, device=dev)
        self.leg_qd = wp.zeros(n, dtype=float, device=dev)
        self.foot_height = wp.zeros(n, dtype=float, device=dev)
        self.contact = wp.zeros(n, dtype=wp.int32, device=dev)
        self.touchdown = wp.zeros(n, dtype=wp.int32, device=dev)
        self.liftoff = wp.zeros(n, dtype=wp.int32, device=dev)
        self._world_mask = wp.zeros(n + 1, dtype=wp.bool, device=dev)
        newton.eval_fk(self.model, self.model.joint_q, self.model.joint_qd, self.state_0)
        self._readout()
        wp.launch(
            reset_contact_kernel,
            dim=n,
            inputs=[wp.ones(n, dtype=wp.bool, device=dev), self.foot_height, self.config.contact_on_m],
            outputs=[self.contact, self.touchdown, self.liftoff],
            device=dev,
        )

    @property
    def state(self):
        """The current Newton state (body_q, body_qd, joint_q, joint_qd)."""
        return self.state_0

    def _readout(self) -> None:
        s = self.state_0
        wp.launch(
            readout_kernel,
            dim=self.num_envs,
            inputs=[
                s.body_q,
                s.body_qd,
                s.joint_q,
                s.joint_qd,
                self.asset.foot_radius_m,
                self.config.contact_on_m,
                self.config.contact_off_m,
            ],
            outputs=[
                self.pos_w,
                self.quat_w,
                self.lin_vel_w,
                self.ang_vel_w,
                self.lin_vel_b,
                self.ang_vel_b,
                self.leg_q,
                self.leg_qd,
                self.foot_height,
                self.contact,
                self.touchdown,
                self.liftoff,
            ],
            device=self.device,
        )

    def substep(self) -> None:
        """One physics step with the current :attr:`rotor_thrust_n`."""
        s0, s1 = self.state_0, self.state_1
        wp.launch(
            rotor_wrench_kernel,
            dim=self.num_envs,
            inputs=[
                s0.body_q,
                self.model.body_com,
                self.rotor_thrust_n,
                self.rotor_pos_b,
                self.rotor_spin,
                self.yaw_torque_per_thrust_m,
            ],
            outputs=[s0.body_f],
            device=self.device,
        )
        self.solver.step(s0, s1, self.control, None, self.config.physics_dt_s)
        self.state_0, self.state_1 = s1, s0
        self._readout()

    def step(self, pre_substep: Callable[[int], None] | None = None) -> None:
        """One control step: ``substeps`` physics steps; ``pre_substep(k)`` runs before each."""
        self.touchdown.zero_()
        self.liftoff.zero_()
        for k in range(self.config.substeps):
            if pre_substep is not None:
                pre_substep(k)
            self.substep()

    def reset(self, mask: wp.array, joint_q: wp.array, joint_qd: wp.array) -> None:
        """Set the joint state of the envs where ``mask`` (bool, num_envs) is true; on the device.

        ``joint_q`` (num_envs, 8) = [x, y, z, qx, qy, qz, qw, leg_q], ``joint_qd`` (num_envs, 7) =
        [v_world (3), omega_world (3), leg_qd]; rows of unmasked envs are ignored. MuJoCo's warm
        start of those worlds is cleared, body poses are recomputed and the contact state restarts.
        """
        import newton

        s = self.state_0
        wp.launch(
            write_joint_state_kernel,
            dim=self.num_envs,
            inputs=[mask, joint_q, joint_qd],
            outputs=[s.joint_q, s.joint_qd, self._world_mask],
            device=self.device,
        )
        self.solver.reset(s, self._world_mask, flags=0)
        newton.eval_fk(self.model, s.joint_q, s.joint_qd, s, mask=mask)
        self._readout()
        wp.launch(
            reset_contact_kernel,
            dim=self.num_envs,
            inputs=[mask, self.foot_height, self.config.contact_on_m],
            outputs=[self.contact, self.touchdown, self.liftoff],
            device=self.device,
        )
