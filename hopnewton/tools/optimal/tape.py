"""One periodic hop of the USD hopper, differentiable: Featherstone and a penalty foot contact on a ``wp.Tape``,
recorded once and replayed (forward and backward) as a Warp graph.

Timing, as the env: the throttles are held for a control step (10 ms); the motor advances once per millisecond
(rotor-speed lag, thrust and electrical power at the lagged speed, ``hopnewton.physics.motor``); the rigid-body step is
``dt_s`` (0.25 ms by default, four steps per motor step). The rollout starts at an apex and runs ``n_ctrl`` control
steps, one hop period T = n_ctrl x 10 ms.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import warp as wp

from hopnewton import DEFAULT_ASSET
from hopnewton.physics.asset import build_model, read_asset
from hopnewton.physics.motor import MotorConfig, motor_params
from hopnewton.tools.optimal.kernels import (
    N_RESIDUALS,
    N_STATE,
    foot_contact_kernel,
    init_state_kernel,
    loss_kernel,
    motor_step_kernel,
    path_penalty_kernel,
    restore_body_f_ext_kernel,
    rotor_wrench_kernel,
)

MOTOR_DT_S = 1.0e-3  # the env's physics step, at which its motor model advances
CONTROL_MS = 10  # motor steps per control step (the env's 100 Hz policy rate)


@dataclass
class TapeConfig:
    """Physics settings of the differentiable hop (SI units)."""

    asset: str = str(DEFAULT_ASSET)
    substeps_per_ms: int = 4
    """Featherstone steps per 1 ms motor step (dt = 0.25 ms: the contact and end-stop gains below need it)."""
    contact_ke_n_m: float = 5000.0
    """Penalty stiffness [N/m] of the foot on the ground. MuJoCo's soft contact (solref 0.002 s, damping ratio 1)
    scales with the effective mass it stops: the 10 g foot at touchdown, the whole 99 g robot when the body hits
    the leg's end-stop. 5000 / 30 is overdamped for the foot and underdamped for the robot; the rebound after
    unpowered drops from 0.4, 0.55 and 0.65 m then lands within 1 cm of MuJoCo's (``--check``)."""
    contact_kd_ns_m: float = 30.0
    """Penalty damping [N s/m] (with the foot's 10 g, kd dt / m = 0.75 < 2: stable at dt = 0.25 ms)."""
    contact_kf_ns_m: float = 40.0
    """Viscous friction slope [N s/m] below the Coulomb limit. At 10 the foot creeps 12 mm forward through a leaning
    stance where MuJoCo's stays within 1 mm (the body then pitches twice as far); at 40 it creeps 1.7 mm. At 100 the
    forward pass is fine but the backward pass diverges (the sticking foot's adjoint)."""
    friction: float = 0.8
    """Coulomb coefficient of the foot-ground pair (the foot's material, which MuJoCo uses by its priority)."""
    leg_limit_kd_ns_m: float = 60.0
    """Damping of the leg's end-stops [N s/m] (the asset's newton:limitDamping is 10): critical for the body on the
    1e4 N/m stop, as MuJoCo's solreflimit (0.002 s, 1) is; at 10 the stop returns 3 cm more rebound from 0.55 m."""
    damper_ramp_m: float = 1.0e-3
    """Penetration over which the contact damper fades in (``foot_contact_kernel``): continuous at touchdown."""
    max_tilt_rad: float = 1.0
    """The env's tilt termination (EnvConfig.max_tilt_rad), a soft path penalty here."""
    min_height_m: float = 0.025
    """The env's low-body termination (EnvConfig.min_body_height_m)."""
    device: str = "cpu"

    @property
    def dt_s(self) -> float:
        return MOTOR_DT_S / self.substeps_per_ms

    def validate(self) -> None:
        if not (isinstance(self.substeps_per_ms, int) and self.substeps_per_ms >= 1):
            raise ValueError(f"substeps_per_ms must be a positive integer, got {self.substeps_per_ms!r}")
        names = ("contact_ke_n_m", "contact_kd_ns_m", "leg_limit_kd_ns_m", "friction", "damper_ramp_m")
        for name in (*names, "max_tilt_rad", "min_height_m"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be a positive finite number, got {value!r}")
        if not (math.isfinite(self.contact_kf_ns_m) and self.contact_kf_ns_m >= 0.0):
            raise ValueError(f"contact_kf_ns_m must be >= 0, got {self.contact_kf_ns_m!r}")


def _step_buffer_solver(model, n_steps: int):
    """A ``SolverFeatherstone`` with one set of joint-space matrices (J, M, P = M J, H = J^T M J, its Cholesky L)
    per step.

    Featherstone keeps these in one solver-owned buffer that every step overwrites; the tape's backward pass would
    then read the last step's matrices for all steps. The hop pitches by tens of degrees, so the mass matrix must
    be rebuilt every step (unlike the vertical touchdowns of ``hopnewton.tools.sensitivity``): :meth:`use_step` points
    the solver at step i's own buffers before step i.
    """
    import newton

    class StepBufferFeatherstone(newton.solvers.SolverFeatherstone):
        NAMES = ("J", "M", "P", "H", "L")

        def __init__(self):
            # MuJoCo has no angular damping: the pitch dynamics must not be damped here either
            super().__init__(model, angular_damping=0.0, update_mass_matrix_interval=1)
            self._buffers = [{k: wp.zeros_like(getattr(self, k)) for k in self.NAMES} for _ in range(n_steps)]

        def use_step(self, i: int) -> None:
            for name, array in self._buffers[i].items():
                setattr(self, name, array)

    return StepBufferFeatherstone()


class HopTape:
    """A hop of ``n_ctrl`` control steps from the apex height ``z0_m`` at mean forward speed ``vx_cmd_m_s``.

    ``evaluate(params, weights)`` returns the loss, its gradient with respect to ``params`` and the trajectory
    readouts; see :mod:`hopnewton.tools.optimal.kernels` for the layout of ``params`` and the loss.
    """

    def __init__(self, n_ctrl: int, z0_m: float, vx_cmd_m_s: float, cfg: TapeConfig | None = None, motor=None):
        import newton

        self.cfg = cfg = cfg or TapeConfig()
        cfg.validate()
        self.motor = motor or MotorConfig()
        self.n_ctrl = int(n_ctrl)
        self.n_ms = self.n_ctrl * CONTROL_MS
        self.n_steps = self.n_ms * cfg.substeps_per_ms
        self.period_s = self.n_ms * MOTOR_DT_S
        self.z0_m, self.vx_cmd_m_s = float(z0_m), float(vx_cmd_m_s)
        self.device = dev = wp.get_device(cfg.device)
        self.asset = asset = read_asset(cfg.asset)
        # the ground contact is foot_contact_kernel's (only the foot meets the ground: a hop whose frame touches
        # it has fallen, the path penalty's low body), so Newton's collision pipeline is not needed
        self.model = model = build_model(asset, 1, str(dev), requires_grad=True)
        limit_kd = model.joint_limit_kd.numpy()
        limit_kd[-1] = cfg.leg_limit_kd_ns_m  # the leg is the last dof (after the FREE joint's six)
        model.joint_limit_kd.assign(limit_kd)
        self.solver = _step_buffer_solver(model, self.n_steps)
        self.states = [model.state(requires_grad=True) for _ in range(self.n_steps + 1)]
        self.control = model.control()

        def zeros(shape, dtype=float, grad=True):
            return wp.zeros(shape, dtype=dtype, device=dev, requires_grad=grad)

        self.n_params = 2 * self.n_ctrl + N_STATE
        self.params = zeros(self.n_params)
        self.weights = zeros(N_RESIDUALS + 1, grad=False)
        self.omega = [zeros((1, 4)) for _ in range(self.n_ms + 1)]
        self.thrust = [zeros((1, 4)) for _ in range(self.n_ms)]
        self.p_elec = [zeros((1, 4)) for _ in range(self.n_ms)]
        self.energy = zeros(1)
        self.penalty = zeros(1)
        self.residual = zeros(N_RESIDUALS)
        self.loss = zeros(1)
        front = asset.rotor_pos_b[:, 0] > 0.0
        self.rotor_group = wp.array(np.where(front, 0, 1).astype(np.int32), dtype=wp.int32, device=dev)
        self.rotor_pos_b = wp.array(asset.rotor_pos_b.astype(np.float32), dtype=wp.vec3, device=dev)
        self.rotor_spin = wp.array(asset.rotor_spin.astype(np.float32), dtype=float, device=dev)
        self._motor = motor_params(self.motor)
        self._alpha = self.motor.lag_alpha(MOTOR_DT_S)
        self._contact = (
            asset.leg_rest_length_m, asset.foot_radius_m, cfg.contact_ke_n_m, cfg.contact_kd_ns_m,
            cfg.contact_kf_ns_m, cfg.friction, cfg.damper_ramp_m,
        )  # fmt: skip
        self._newton = newton
        self._graph = None
        self._record()

    # -- recording ------------------------------------------------------------------------------

    def _forward(self) -> None:
        cfg, dev, model = self.cfg, self.device, self.model
        s0 = self.states[0]
        for a in (self.energy, self.penalty):
            a.zero_()
        wp.launch(
            init_state_kernel,
            1,
            [self.params, self.n_ctrl, self.z0_m],
            [s0.joint_q, s0.joint_qd, self.rotor_group, self.motor.omega_max, self.omega[0]],
            device=dev,
        )
        self._newton.eval_fk(model, s0.joint_q, s0.joint_qd, s0)
        cos_max_tilt = math.cos(cfg.max_tilt_rad)
        i = 0
        for j in range(self.n_ms):
            wp.launch(
                motor_step_kernel,
                4,
                [self.params, self.n_ctrl, j // CONTROL_MS, self.rotor_group, self._motor, self._alpha, MOTOR_DT_S],
                [self.omega[j], self.omega[j + 1], self.thrust[j], self.p_elec[j], self.energy],
                device=dev,
            )
            for _ in range(cfg.substeps_per_ms):
                s_in, s_out = self.states[i], self.states[i + 1]
                s_in.clear_forces()
                wp.launch(
                    foot_contact_kernel, 1, [s_in.joint_q, s_in.joint_qd, *self._contact], [s_in.body_f], device=dev
                )
                wp.launch(
                    rotor_wrench_kernel,
                    1,
                    [s_in.joint_q, self.thrust[j], self.rotor_pos_b, self.rotor_spin, self.motor.yaw_torque_per_thrust],
                    [s_in.body_f],
                    device=dev,
                )
                self.solver.use_step(i)
                self.solver.step(s_in, s_out, self.control, None, cfg.dt_s)
                self.tape.record_func(backward=self._restore_f_ext(s_out), arrays=[])
                i += 1
            wp.launch(
                path_penalty_kernel,
                1,
                [self.states[i].joint_q, cos_max_tilt, cfg.min_height_m, MOTOR_DT_S],
                [self.penalty],
                device=dev,
            )
        end = self.states[self.n_steps]
        wp.launch(
            loss_kernel,
            1,
            [
                self.params,
                self.n_ctrl,
                end.joint_q,
                end.joint_qd,
                self.omega[self.n_ms],
                self.rotor_group,
                self.motor.omega_max,
                self.z0_m,
                self.vx_cmd_m_s,
                self.period_s,
                self.energy,
                self.penalty,
                self.weights,
            ],
            [self.residual, self.loss],
            device=dev,
        )

    def _restore_f_ext(self, state):
        def restore() -> None:
            wp.launch(
                restore_body_f_ext_kernel,
                self.model.body_count,
                [state.body_q_com, state.body_solve_origin],
                [state.body_f_ext],
                device=self.device,
            )

        return restore

    def _record(self) -> None:
        """Record the tape; where the device can capture graphs (CUDA, and the CPU in Warp >= 1.19), capture the
        gradient zeroing and the forward + backward pass as two graphs, then replay them."""
        self.tape = wp.Tape()
        with wp.ScopedDevice(self.device):
            if self._can_capture():
                with wp.ScopedCapture(device=self.device) as cap:
                    with self.tape:
                        self._forward()
                    self.tape.backward(self.loss)
                self._graph = cap.graph
                with wp.ScopedCapture(device=self.device) as cap:
                    self.tape.zero()
                self._zero_graph = cap.graph

    def _can_capture(self) -> bool:
        return self.device.is_cuda or (self.device.is_cpu and hasattr(wp, "capture_launch"))

    # -- evaluation -----------------------------------------------------------------------------

    def evaluate(self, params: np.ndarray, weights: np.ndarray) -> tuple[float, np.ndarray]:
        """(loss, d loss / d params) at ``params`` (n_params,) with residual weights ``weights`` (N_RESIDUALS + 1,)."""
        params = np.asarray(params, np.float32)
        if params.shape != (self.n_params,):
            raise ValueError(f"params must have shape ({self.n_params},), got {params.shape}")
        self.params.assign(params)
        self.weights.assign(np.asarray(weights, np.float32))
        if self._graph is not None:
            wp.capture_launch(self._zero_graph)
            wp.capture_launch(self._graph)
        else:
            self.tape.zero()
            self.tape = wp.Tape()
            with self.tape:
                self._forward()
            self.tape.backward(self.loss)
        return float(self.loss.numpy()[0]), self.params.grad.numpy().astype(np.float64)

    def readout(self) -> dict[str, np.ndarray]:
        """The last evaluated hop, sampled every 1 ms motor step (n_ms + 1 rows; power and thrust n_ms rows)."""
        k = self.cfg.substeps_per_ms
        q = np.stack([self.states[j * k].joint_q.numpy() for j in range(self.n_ms + 1)]).astype(np.float64)
        qd = np.stack([self.states[j * k].joint_qd.numpy() for j in range(self.n_ms + 1)]).astype(np.float64)
        foot_z = np.array([self.states[j * k].body_q.numpy()[1][2] for j in range(self.n_ms + 1)], np.float64)
        return {
            "t_s": np.arange(self.n_ms + 1) * MOTOR_DT_S,
            "joint_q": q,
            "joint_qd": qd,
            "foot_height_m": foot_z - self.asset.foot_radius_m,
            "thrust_n": np.concatenate([a.numpy() for a in self.thrust]).astype(np.float64),
            "p_elec_w": np.concatenate([a.numpy() for a in self.p_elec]).astype(np.float64),
            "omega_rad_s": np.concatenate([a.numpy() for a in self.omega]).astype(np.float64),
            "energy_j": float(self.energy.numpy()[0]),
            "residual": self.residual.numpy().astype(np.float64),
            "penalty": float(self.penalty.numpy()[0]),
        }
