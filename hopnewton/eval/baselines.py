"""Non-learned baselines on the policy's own interface: observation (N, 18) -> throttle (N, 4).

:class:`HoverController` is the paper's "continuous flying" power baseline: it never uses the leg; it
holds the COM at ``z_tgt`` and flies forward at ``v_x_cmd`` by tilting the thrust vector, like a plain
quadcopter position/velocity loop. It reads only the 18-D observation (``OBS_LAYOUT``), so it runs
wherever a trained policy runs (evaluate, export_usd), with the same action mapping.

Loops, all in the world frame except the attitude loop (body frame):

    a_x = k_v (v_x_cmd - v_x),  a_y = -k_v v_y                     (clamped to g tan(max_tilt))
    a_z = k_p (z_tgt - z) - k_d v_z + k_i int(z_tgt - z) dt        (PID; integral per env, only near z_tgt)
    f_des = m (a_x, a_y, g + a_z),  T = f_des . z_b                 collective thrust [N]
    tau_b = J (k_att (z_b x z_des)_b - d_att omega_b)               attitude PD, z_des = f_des / |f_des|
    [F_0..F_3] = A^-1 [T, tau_x, tau_y, tau_z],  throttle_i = F_i / F_max

``A`` is the mixer of :func:`hopnewton.physics.sim.rotor_wrench`: thrust sum, roll torque sum_i y_i F_i, pitch
torque -sum_i x_i F_i, yaw torque -sum_i s_i (K_m / K_f) F_i. Throttle is linear in steady-state
thrust (``F = u F_max``), so the mixer output maps straight to throttle; the 23 ms rotor lag is left to
the loop's margins (the attitude loop runs at 12 rad/s, about a fifth of the lag's corner 1 / tau).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from hopnewton import G
from hopnewton.env.observations import OBS_LAYOUT
from hopnewton.physics.motor import MotorConfig
from hopnewton.physics.rotations import quat_to_matrix_torch

_COL = {f.name: f.columns for f in OBS_LAYOUT}


@dataclass
class HoverGains:
    """Loop gains of :class:`HoverController` (SI units)."""

    kp_z: float = 25.0
    """Altitude stiffness [1/s^2] (natural frequency 5 rad/s with kd_z = 10: critically damped)."""
    kd_z: float = 10.0
    """Altitude damping [1/s]."""
    ki_z: float = 4.0
    """Altitude integral [1/s^3]: removes the offset of a mass that differs from the nominal one."""
    integral_band_m: float = 0.03
    """Integrate only while |z_tgt - z| is below this [m] (conditional integration: no windup on the climb)."""
    integral_limit_m_s: float = 0.5
    """Clamp of the altitude integral int(z_tgt - z) dt [m s]."""
    k_v: float = 1.5
    """Horizontal velocity gain [1/s]."""
    max_tilt_rad: float = 0.35
    """Largest commanded tilt of the thrust vector from vertical."""
    k_att: float = 144.0
    """Attitude stiffness [1/s^2] (12 rad/s)."""
    d_att: float = 19.2
    """Attitude damping [1/s] (damping ratio 0.8)."""
    d_yaw: float = 5.0
    """Yaw-rate damping [1/s]; the heading itself is not held (the observation has no heading target)."""


def mixer_matrix(rotor_pos_b: np.ndarray, rotor_spin: np.ndarray, yaw_torque_per_thrust_m: float) -> np.ndarray:
    """(4, 4) map from rotor thrusts [N] to [collective thrust, tau_x, tau_y, tau_z] about the body origin.

    Same convention as ``hopnewton.physics.sim.rotor_wrench``: r x (0, 0, F) = (y F, -x F, 0), reaction torque
    -spin (K_m / K_f) F about z_body.
    """
    pos = np.asarray(rotor_pos_b, np.float64)
    spin = np.asarray(rotor_spin, np.float64)
    return np.stack([np.ones(4), pos[:, 1], -pos[:, 0], -spin * yaw_torque_per_thrust_m])


class HoverController:
    """Batched PID hover-and-translate controller; ``controller(obs) -> throttle`` (N, 4) in [0, 1].

    Args:
        mass_kg: the mass it compensates (nominal; the integral absorbs a mismatch).
        inertia_kgm2: (3,) diagonal body inertia.
        rotor_pos_b, rotor_spin: rotor layout (``HopperAsset``).
        motor: rotor constants (F_max, K_m / K_f).
        dt_s: control period (integrates the altitude error).
        num_envs: batch size (the integral state).
    """

    def __init__(
        self,
        mass_kg: float,
        inertia_kgm2: np.ndarray,
        rotor_pos_b: np.ndarray,
        rotor_spin: np.ndarray,
        motor: MotorConfig,
        dt_s: float,
        num_envs: int,
        gains: HoverGains | None = None,
        device: str | torch.device = "cpu",
    ):
        self.gains = gains or HoverGains()
        self.mass_kg = float(mass_kg)
        self.dt_s = float(dt_s)
        self.f_max_n = motor.f_max_n
        self.device = torch.device(device)
        self.inertia = torch.as_tensor(np.asarray(inertia_kgm2, np.float32), device=self.device)
        mix = mixer_matrix(rotor_pos_b, rotor_spin, motor.yaw_torque_per_thrust)
        self.unmix = torch.as_tensor(np.linalg.inv(mix).astype(np.float32), device=self.device)
        self.integral = torch.zeros(num_envs, device=self.device)

    @classmethod
    def for_env(cls, env, gains: HoverGains | None = None) -> HoverController:
        """A controller for a :class:`hopnewton.env.env.HopEnv` (nominal mass and layout of its asset)."""
        a = env.sim.asset
        return cls(
            a.total_mass_kg,
            a.body_inertia_kgm2,
            a.rotor_pos_b,
            a.rotor_spin,
            env.cfg.motor,
            env.control_dt,
            env.num_envs,
            gains,
            device=env.device,
        )

    def reset(self, mask: torch.Tensor | None = None) -> None:
        """Clear the altitude integral of the envs in ``mask`` (bool (N,)), or of all."""
        if mask is None:
            self.integral.zero_()
        else:
            self.integral[mask.to(self.integral.device).bool()] = 0.0

    @torch.no_grad()
    def __call__(self, obs: torch.Tensor) -> torch.Tensor:
        g = self.gains
        obs = obs.to(self.device, torch.float32)
        z = obs[:, _COL["z"]].squeeze(-1)
        rot = quat_to_matrix_torch(obs[:, _COL["quat_xyzw"]])
        v_w = (rot @ obs[:, _COL["lin_vel_b"]].unsqueeze(-1)).squeeze(-1)
        w_b = obs[:, _COL["ang_vel_b"]]
        vx_cmd = obs[:, _COL["v_x_cmd"]].squeeze(-1)
        z_tgt = obs[:, _COL["z_tgt"]].squeeze(-1)

        err_z = z_tgt - z
        near = (err_z.abs() < g.integral_band_m).float()
        self.integral = torch.clamp(
            self.integral + near * err_z * self.dt_s, -g.integral_limit_m_s, g.integral_limit_m_s
        )
        a_z = torch.clamp(g.kp_z * err_z - g.kd_z * v_w[:, 2] + g.ki_z * self.integral, -0.8 * G, 0.8 * G)
        a_max = G * np.tan(g.max_tilt_rad)
        a_xy = torch.stack([vx_cmd - v_w[:, 0], -v_w[:, 1]], dim=-1) * g.k_v
        a_xy = a_xy * torch.clamp(a_max / torch.linalg.norm(a_xy, dim=-1, keepdim=True).clamp_min(1e-9), max=1.0)
        f_des = self.mass_kg * torch.cat([a_xy, (G + a_z).unsqueeze(-1)], dim=-1)

        z_b = rot[:, :, 2]
        thrust = torch.clamp((f_des * z_b).sum(-1), min=0.0)
        z_des = f_des / torch.linalg.norm(f_des, dim=-1, keepdim=True).clamp_min(1e-9)
        err_att_b = (rot.transpose(1, 2) @ torch.linalg.cross(z_b, z_des).unsqueeze(-1)).squeeze(-1)
        acc_b = g.k_att * err_att_b - g.d_att * w_b
        acc_b[:, 2] = -g.d_yaw * w_b[:, 2]
        torque_b = self.inertia * acc_b
        wrench = torch.cat([thrust.unsqueeze(-1), torque_b], dim=-1)
        rotor_thrust = wrench @ self.unmix.T
        return torch.clamp(rotor_thrust / self.f_max_n, 0.0, 1.0)


class ZeroController:
    """The passive hopper: throttle 0 on every rotor."""

    def __init__(self, num_envs: int, device: str | torch.device = "cpu"):
        self.throttle = torch.zeros(num_envs, 4, device=device)

    def reset(self, mask: torch.Tensor | None = None) -> None:
        pass

    def __call__(self, obs: torch.Tensor) -> torch.Tensor:
        return self.throttle.clone()
