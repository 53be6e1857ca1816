"""Differentiable impact sensitivity (paper Sec. II-A, eq. (1)) and gradient-based identification.

The paper states the touchdown reset map as a saltation matrix

    qdot+ = Delta(q, xi) qdot-,   Delta = I - M^-1 J_c^T Lambda (I + E) J_c,   E = diag(e, 0, 0),

with xi = [e, m] (restitution, robot mass), and claims that J_xi = d qdot+ / d xi becomes
ill-conditioned as the leg stiffens. This module measures J_xi in a differentiable Newton
simulation of the USD hopper and compares it with central finite differences and with eq. (1).

Simulator: ``SolverFeatherstone`` (generalized coordinates, so qdot is the paper's 7-vector) with
Warp's ``wp.Tape``, penalty contacts from a ``CollisionPipeline`` run on every step inside the tape
(explicit broad phase, the foot-sphere / ground pair only), time step ``dt_s`` (0.25 ms default).

Coordinates (Newton's FREE + PRISMATIC joint velocity, all world frame, zero tilt):
    qdot = [v_body (3) m/s, omega_body (3) rad/s, qdot_leg m/s]
where v_body is the COM velocity of the 0.089 kg body (not of body + foot) and qdot_leg is the
leg *compression* rate (q > 0 shortens the leg), so qdot_leg = -dl_s/dt in the paper's notation.

The contact parameter. Newton's penalty law between the foot sphere and the ground is
    f_n = -ke d - kd min(v_n, 0)        (d < 0 penetration [m], v_n normal velocity [m/s]),
a linear spring with a damper that acts only while the foot is still approaching. For an isolated
mass m_f this law has the exact, speed-independent restitution
    e(zeta) = exp(-zeta / sqrt(1 - zeta^2) * atan2(sqrt(1 - zeta^2), zeta)),  zeta = kd / (2 sqrt(ke m_f))
(compression is a damped oscillation to the deepest point; the undamped rebound returns omega*x_max).
We differentiate the contact damping ``kd`` [N s/m] (one value shared by foot and ground, so the
pair average Newton forms equals it) and map it to ``e`` with this formula (``restitution_from_kd``).
The mass parameter is the body mass m_b = ``model.body_mass[body]`` [kg] (the 10 g foot held
fixed, body inertia held fixed: the drop is vertical, so inertia does not enter).

qdot+ is the generalized velocity a fixed window ``window_s`` (3 ms) after touchdown. The run
starts at touchdown (foot sphere tangent to the ground, qdot- = [0, 0, -v_td, 0, 0, 0, 0]): the
preceding free fall is independent of (kd, m_b), so touchdown time and qdot- do not depend on xi.
3 ms is the isolated-foot contact duration at the nominal kd (2.8 ms), rounded up to whole steps.

The identification (``identify``) fits (kd, m_b) to noisy body and foot heights of a simulated
touchdown-and-stance trajectory by L-BFGS on the log-parameters, with gradients from the tape.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import warp as wp

from hopnewton import DEFAULT_ASSET, REPO_ROOT

BODY_PATH = "/World/Hopper/body"
FOOT_PATH = "/World/Hopper/foot"
FOOT_COLLIDER_PATH = "/World/Hopper/foot/foot_collider"
LEG_DOF = 6  # index of the prismatic leg in joint_qd (after the 6 FREE-joint dofs)
QDOT_NAMES = ("vx_b", "vy_b", "vz_b", "wx_b", "wy_b", "wz_b", "qd_leg")


@dataclass
class ImpactConfig:
    """Simulation and contact settings for the touchdown experiments (SI units)."""

    asset: str = str(DEFAULT_ASSET)
    """USD file of the hopper."""
    dt_s: float = 2.5e-4
    """Featherstone step [s]. The contact oscillator (omega = 1000 rad/s on the 10 g foot) needs dt << 1 ms."""
    contact_ke_n_m: float = 1.0e4
    """Penalty contact stiffness [N/m], foot and ground (Newton averages the two)."""
    contact_kd_ns_m: float = 10.0
    """Nominal penalty contact damping [N s/m]; zeta = 0.5, e = 0.546 on the isolated foot."""
    contact_kf_ns_m: float = 10.0
    """Viscous friction gain [N s/m] (irrelevant for vertical drops; the default 1000 is unstable)."""
    window_s: float = 3.0e-3
    """qdot+ is read this long after touchdown [s]."""
    device: str = "cpu"

    def validate(self) -> None:
        for name in ("dt_s", "contact_ke_n_m", "contact_kd_ns_m", "window_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be a positive finite number, got {value}")
        if not (math.isfinite(self.contact_kf_ns_m) and self.contact_kf_ns_m >= 0.0):
            raise ValueError(f"contact_kf_ns_m must be >= 0, got {self.contact_kf_ns_m}")
        if self.window_s < self.dt_s:
            raise ValueError(f"window_s ({self.window_s}) must be at least one step dt_s ({self.dt_s})")
        if not Path(self.asset).is_file():
            raise ValueError(f"asset not found: {self.asset}")


def _check_positive(name: str, value: float) -> float:
    value = float(value)
    if not (math.isfinite(value) and value > 0.0):
        raise ValueError(f"{name} must be a positive finite number, got {value}")
    return value


# ----------------------------------------------------------------------------------------------
# Closed forms (float64 NumPy)


def restitution_from_zeta(zeta: float) -> float:
    """Restitution of a mass on a spring with compression-only damping, as a function of damping ratio.

    e = exp(-zeta * phi(zeta)), phi = atan2(sqrt(1-zeta^2), zeta) / sqrt(1-zeta^2) for zeta < 1,
    1 at zeta = 1, atanh(sqrt(zeta^2-1)/zeta) / sqrt(zeta^2-1) for zeta > 1. Dimensionless.
    """
    zeta = float(zeta)
    if zeta < 0.0:
        raise ValueError(f"damping ratio must be >= 0, got {zeta}")
    if zeta == 0.0:
        return 1.0
    if abs(zeta - 1.0) < 1e-9:
        return math.exp(-1.0)
    if zeta < 1.0:
        s = math.sqrt(1.0 - zeta * zeta)
        phi = math.atan2(s, zeta) / s
    else:
        s = math.sqrt(zeta * zeta - 1.0)
        phi = math.atanh(s / zeta) / s
    return math.exp(-zeta * phi)


def damping_ratio(kd_ns_m: float, ke_n_m: float, mass_kg: float) -> float:
    """zeta = kd / (2 sqrt(ke m)) of the contact spring-damper on a mass [dimensionless]."""
    return kd_ns_m / (2.0 * math.sqrt(ke_n_m * mass_kg))


def restitution_from_kd(kd_ns_m: float, ke_n_m: float, mass_kg: float) -> float:
    """Effective restitution e of Newton's penalty contact (ke, kd) on an isolated mass [dimensionless]."""
    return restitution_from_zeta(damping_ratio(kd_ns_m, ke_n_m, mass_kg))


def drestitution_dkd(kd_ns_m: float, ke_n_m: float, mass_kg: float) -> float:
    """de/dkd [1/(N s/m)] of ``restitution_from_kd`` (float64 central difference of the closed form)."""
    h = 1e-6 * max(kd_ns_m, 1e-3)
    return (restitution_from_kd(kd_ns_m + h, ke_n_m, mass_kg) - restitution_from_kd(kd_ns_m - h, ke_n_m, mass_kg)) / (
        2.0 * h
    )


def isolated_contact_duration(kd_ns_m: float, ke_n_m: float, mass_kg: float) -> float:
    """Contact time [s] of an isolated mass under the penalty law: damped compression + undamped rebound."""
    omega = math.sqrt(ke_n_m / mass_kg)
    zeta = damping_ratio(kd_ns_m, ke_n_m, mass_kg)
    if zeta < 1.0:
        s = math.sqrt(1.0 - zeta * zeta)
        t_c = math.atan2(s, zeta) / (omega * s)
    elif zeta == 1.0:
        t_c = 1.0 / omega
    else:
        s = math.sqrt(zeta * zeta - 1.0)
        t_c = math.log((zeta + s) / (zeta - s)) / (2.0 * s * omega)
    return t_c + 0.5 * math.pi / omega


def _skew(r: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -r[2], r[1]], [r[2], 0.0, -r[0]], [-r[1], r[0], 0.0]])


@dataclass(frozen=True)
class HopperInertia:
    """The rigid-body data eq. (1) needs, read from the Newton model (SI units)."""

    body_mass_kg: float
    foot_mass_kg: float
    body_inertia_kgm2: np.ndarray  # (3, 3) about the body COM, world = body frame at zero tilt
    foot_inertia_kgm2: np.ndarray  # (3, 3)
    leg_rest_length_m: float  # body COM to foot centre at q = 0
    foot_radius_m: float


def saltation_terms(p: HopperInertia, leg_q_m: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Generalized mass matrix M (7, 7) and contact Jacobian J_c (3, 7) at zero tilt.

    Coordinates as the module docstring: [v_b, omega, qdot_leg]. Foot velocity
    v_f = v_b + omega x r_f + e_z qdot_leg with r_f = (0, 0, -(L0 - q)); the contact point sits one
    foot radius below the foot centre. Rows of J_c are ordered (normal z, tangent x, tangent y).
    """
    r_f = np.array([0.0, 0.0, -(p.leg_rest_length_m - leg_q_m)])
    r_c = r_f + np.array([0.0, 0.0, -p.foot_radius_m])
    e_z = np.array([[0.0], [0.0], [1.0]])
    j_f = np.hstack([np.eye(3), -_skew(r_f), e_z])
    j_c = np.hstack([np.eye(3), -_skew(r_c), e_z])[[2, 0, 1]]
    m = np.zeros((7, 7))
    m[:3, :3] += p.body_mass_kg * np.eye(3)
    m[3:6, 3:6] += p.body_inertia_kgm2 + p.foot_inertia_kgm2
    m += p.foot_mass_kg * j_f.T @ j_f
    return m, j_c


def saltation_matrix(p: HopperInertia, e: float, leg_q_m: float = 0.0) -> np.ndarray:
    """Eq. (1): Delta = I - M^-1 J_c^T Lambda (I + E) J_c, E = diag(e, 0, 0), Lambda = (J_c M^-1 J_c^T)^-1."""
    m, j_c = saltation_terms(p, leg_q_m)
    m_inv = np.linalg.inv(m)
    lam = np.linalg.inv(j_c @ m_inv @ j_c.T)
    return np.eye(7) - m_inv @ j_c.T @ lam @ (np.eye(3) + np.diag([e, 0.0, 0.0])) @ j_c


def saltation_jacobian(p: HopperInertia, e: float, qdot_minus: np.ndarray) -> np.ndarray:
    """J_xi of eq. (1): columns d qdot+/d e and d qdot+/d m_b, shape (7, 2), float64.

    d/de is exact (Delta is affine in e); d/dm_b is a float64 central difference of Delta(m_b) qdot-.
    """
    m, j_c = saltation_terms(p)
    m_inv = np.linalg.inv(m)
    lam = np.linalg.inv(j_c @ m_inv @ j_c.T)
    d_de = -m_inv @ j_c.T @ lam @ np.diag([1.0, 0.0, 0.0]) @ j_c @ qdot_minus
    h = 1e-6 * p.body_mass_kg

    def with_mass(mb: float) -> np.ndarray:
        q = HopperInertia(**{**p.__dict__, "body_mass_kg": mb})
        return saltation_matrix(q, e) @ qdot_minus

    d_dm = (with_mass(p.body_mass_kg + h) - with_mass(p.body_mass_kg - h)) / (2.0 * h)
    return np.stack([d_de, d_dm], axis=1)


def condition_number(j: np.ndarray) -> float:
    """sigma_max / sigma_min of a (rows, 2) Jacobian; inf when the smallest singular value is 0."""
    s = np.linalg.svd(np.asarray(j, dtype=np.float64), compute_uv=False)
    return float(s[0] / s[-1]) if s[-1] > 1e-14 * max(s[0], 1e-300) else math.inf


# ----------------------------------------------------------------------------------------------
# Warp kernels


@wp.func
def height_residual_sq(z_sim: float, z_meas: float, weight: float, inv_sigma: float) -> float:
    """0.5 w ((z_sim - z_meas) / sigma)^2: one measurement's negative log-likelihood [dimensionless]."""
    r = (z_sim - z_meas) * inv_sigma
    return 0.5 * weight * r * r


@wp.kernel
def height_loss_kernel(
    body_q: wp.array[wp.transform],
    body_index: wp.array[int],
    z_meas: wp.array2d[float],
    weight: wp.array2d[float],
    sample: int,
    inv_sigma: float,
    loss: wp.array[float],
):
    """Adds the residuals of the heights z [m] of bodies ``body_index`` to loss[0].

    z_meas and weight are (samples, bodies); a weight of 0 drops a measurement.
    """
    i = wp.tid()
    z = wp.transform_get_translation(body_q[body_index[i]])[2]
    wp.atomic_add(loss, 0, height_residual_sq(z, z_meas[sample, i], weight[sample, i], inv_sigma))


def height_loss_np(z_sim: np.ndarray, z_meas: np.ndarray, sigma: float, weight: np.ndarray | None = None) -> float:
    """Float64 reference of the summed ``height_loss_kernel`` over samples and bodies."""
    r = (np.asarray(z_sim, np.float64) - np.asarray(z_meas, np.float64)) / sigma
    w = np.ones_like(r) if weight is None else np.asarray(weight, np.float64)
    return float(0.5 * np.sum(w * r * r))


def foot_flight_weights(z_meas: np.ndarray, foot_radius_m: float) -> np.ndarray:
    """Weights (samples, 2): all body heights; foot heights only until the foot lands again.

    In Newton's penalty law the damper switches on with a finite force kd |v| at the first step of
    penetration, so the step at which a *re*-contact begins makes the predicted foot trajectory jump
    as the parameters move: the loss becomes piecewise smooth with steps ~0.6 sigma per sample (see
    docs/SENSITIVITY.md). The touchdown itself is at step 0 for every parameter value and is kept.
    The cut is found from the measurements: the first sample after the rebound apex whose measured
    foot-centre height is below one foot radius.
    """
    w = np.ones_like(z_meas, dtype=np.float64)
    foot = z_meas[:, 1]
    apex = int(np.argmax(foot))
    down = np.flatnonzero(foot[apex:] < foot_radius_m)
    if len(down):
        w[apex + int(down[0]) :, 1] = 0.0
    return w


# ----------------------------------------------------------------------------------------------
# The differentiable touchdown simulation


class TouchdownSim:
    """Featherstone rollouts of a vertical touchdown of the USD hopper, recorded on a ``wp.Tape``.

    One instance preallocates ``max_steps + 1`` states and ``max_steps`` contact buffers (the tape
    keeps every intermediate), so rollouts up to that length reuse them. The differentiable
    parameters are ``model.shape_material_kd`` (all shapes set to one kd) and ``model.body_mass``.
    """

    def __init__(self, cfg: ImpactConfig, max_steps: int):
        import newton

        cfg.validate()
        self.cfg = cfg
        self.device = wp.get_device(cfg.device)
        self.max_steps = int(max_steps)
        with wp.ScopedDevice(self.device):
            builder = newton.ModelBuilder()
            newton.solvers.SolverMuJoCo.register_custom_attributes(builder)  # reads mjc:stiffness, the leg spring
            builder.add_usd(cfg.asset)
            builder.add_ground_plane()
            model = builder.finalize(requires_grad=True)
        self.model = model
        labels = list(model.body_label)
        shapes = list(model.shape_label)
        self.body = labels.index(BODY_PATH)
        self.foot = labels.index(FOOT_PATH)
        self.foot_shape = shapes.index(FOOT_COLLIDER_PATH)
        self.ground_shape = int(np.flatnonzero(model.shape_body.numpy() == -1)[0])
        n_shapes = model.shape_count
        model.shape_material_ke.assign(np.full(n_shapes, cfg.contact_ke_n_m, np.float32))
        model.shape_material_kf.assign(np.full(n_shapes, cfg.contact_kf_ns_m, np.float32))
        self.nominal_leg_k_n_m = float(model.joint_stiffness.numpy()[LEG_DOF])
        if self.nominal_leg_k_n_m <= 0.0:
            raise ValueError("the leg spring (mjc:stiffness) was not imported: joint_stiffness is 0")
        self.nominal_body_mass_kg = float(model.body_mass.numpy()[self.body])
        inertia = model.body_inertia.numpy().astype(np.float64)
        self.inertia = HopperInertia(
            body_mass_kg=self.nominal_body_mass_kg,
            foot_mass_kg=float(model.body_mass.numpy()[self.foot]),
            body_inertia_kgm2=inertia[self.body],
            foot_inertia_kgm2=inertia[self.foot],
            leg_rest_length_m=float(-model.joint_X_p.numpy()[1][2]),
            foot_radius_m=float(model.shape_scale.numpy()[self.foot_shape][0]),
        )
        self.window_steps = int(round(cfg.window_s / cfg.dt_s))
        pairs = wp.array(np.array([[self.ground_shape, self.foot_shape]], np.int32), dtype=wp.vec2i, device=self.device)
        self.pipeline = newton.CollisionPipeline(
            model, broad_phase="explicit", shape_pairs_filtered=pairs, requires_grad=True
        )
        # The mass matrix is built once per rollout (first step) and reused: Featherstone keeps M/H/L in
        # one solver buffer, so rebuilding it every step would overwrite values the tape needs in the
        # backward pass. At zero tilt the (z, leg) block of M does not depend on q, so this is exact here.
        self.solver = newton.solvers.SolverFeatherstone(model, update_mass_matrix_interval=2**30)
        self.states = [model.state(requires_grad=True) for _ in range(self.max_steps + 1)]
        self.contacts = [self.pipeline.contacts() for _ in range(self.max_steps)]
        self.control = model.control()
        self.loss = wp.zeros(1, dtype=float, device=self.device, requires_grad=True)
        self._newton = newton
        self.set_params(cfg.contact_kd_ns_m, self.nominal_body_mass_kg, self.nominal_leg_k_n_m)

    # -- parameters -----------------------------------------------------------------------------

    def set_params(self, kd_ns_m: float, body_mass_kg: float, leg_k_n_m: float | None = None) -> None:
        """Write contact damping [N s/m], body mass [kg] and optionally leg stiffness [N/m] into the model."""
        _check_positive("contact damping kd", kd_ns_m)
        _check_positive("body mass", body_mass_kg)
        self.model.shape_material_kd.assign(np.full(self.model.shape_count, kd_ns_m, np.float32))
        mass = self.model.body_mass.numpy()
        mass[self.body] = body_mass_kg
        self.model.body_mass.assign(mass)
        if leg_k_n_m is not None:
            _check_positive("leg stiffness", leg_k_n_m)
            k = self.model.joint_stiffness.numpy()
            k[LEG_DOF] = leg_k_n_m
            self.model.joint_stiffness.assign(k)

    def param_grads(self) -> np.ndarray:
        """(d/dkd, d/dm_b) of the last backward pass. kd enters the pair as (kd_foot + kd_ground)/2 of one value."""
        g_kd = self.model.shape_material_kd.grad.numpy()
        g_m = self.model.body_mass.grad.numpy()
        return np.array([g_kd[self.foot_shape] + g_kd[self.ground_shape], g_m[self.body]], np.float64)

    # -- rollout --------------------------------------------------------------------------------

    def touchdown_state(self, v_td_m_s: float, clearance_m: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """joint_q, joint_qd with the foot sphere ``clearance_m`` above the ground moving down at v_td [m/s]."""
        q = self.model.joint_q.numpy().copy()
        q[2] = self.inertia.leg_rest_length_m + self.inertia.foot_radius_m + clearance_m
        q[LEG_DOF + 1] = 0.0
        qd = np.zeros(7, np.float32)
        qd[2] = -v_td_m_s
        return q, qd

    def rollout(self, q0: np.ndarray, qd0: np.ndarray, n_steps: int, on_step=None) -> None:
        """Step ``n_steps`` from (q0, qd0) with fresh contacts each step. Call inside ``wp.Tape`` to record.

        ``on_step(i, state)`` is called after state i (0..n_steps) exists, e.g. to add a loss term.
        """
        if n_steps > self.max_steps:
            raise ValueError(f"n_steps {n_steps} exceeds the preallocated {self.max_steps}")
        s0 = self.states[0]
        s0.joint_q.assign(q0)
        s0.joint_qd.assign(qd0)
        self._newton.eval_fk(self.model, s0.joint_q, s0.joint_qd, s0)
        # Re-derive Featherstone's spatial inertia from body_mass on the tape (gradient path to m_b)
        # and force the mass matrix rebuild on the first step.
        self.solver.notify_model_changed(self._newton.ModelFlags.BODY_INERTIAL_PROPERTIES)
        if on_step is not None:
            on_step(0, s0)
        dt = self.cfg.dt_s
        for i in range(n_steps):
            s_in, s_out = self.states[i], self.states[i + 1]
            self.pipeline.collide(s_in, self.contacts[i])
            s_in.clear_forces()
            self.solver.step(s_in, s_out, self.control, self.contacts[i], dt)
            if on_step is not None:
                on_step(i + 1, s_out)

    def qdot_after(self, v_td_m_s: float) -> np.ndarray:
        """qdot+ (7,) one window after touchdown at v_td, no tape (for finite differences)."""
        q0, qd0 = self.touchdown_state(v_td_m_s)
        self.rollout(q0, qd0, self.window_steps)
        return self.states[self.window_steps].joint_qd.numpy().astype(np.float64)

    def qdot_jacobian(self, v_td_m_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Tape J_xi = d qdot+/d(kd, m_b), shape (7, 2), and qdot+ (7,).

        One fresh forward recording per row: a Warp backward pass replays the solver's atomic
        accumulations (contact wrenches, joint forces) into their forward buffers, so a second
        backward pass over the same tape would read corrupted values.
        """
        q0, qd0 = self.touchdown_state(v_td_m_s)
        out = self.states[self.window_steps].joint_qd
        jac = np.zeros((7, 2))
        qdot_plus = np.zeros(7)
        for row in range(7):
            tape = wp.Tape()
            with tape:
                self.rollout(q0, qd0, self.window_steps)
            qdot_plus = out.numpy().astype(np.float64)
            seed = np.zeros(7, np.float32)
            seed[row] = 1.0
            tape.backward(grads={out: wp.array(seed, dtype=float, device=self.device)})
            jac[row] = self.param_grads()
            tape.zero()
            tape.reset()
        return jac, qdot_plus

    def isolated_foot_restitution(self, kd_ns_m: float) -> tuple[float, float]:
        """Simulated restitution e_sim of the foot alone and de_sim/dkd [1/(N s/m)] from the tape.

        The same model, step and contact, with the leg spring, leg damper and gravity switched off,
        so the foot meets the ground as a free 10 g mass (the body floats on, untouched). e_sim is
        the foot's vertical speed after it has left the ground over the touchdown speed; it is the
        discrete-time (dt_s) counterpart of ``restitution_from_kd``.
        """
        model = self.model
        saved = {name: getattr(model, name).numpy().copy() for name in ("joint_stiffness", "joint_damping", "gravity")}
        body_mass = float(model.body_mass.numpy()[self.body])
        self.set_params(kd_ns_m, body_mass)
        k = saved["joint_stiffness"].copy()
        k[LEG_DOF] = 0.0
        b = saved["joint_damping"].copy()
        b[LEG_DOF] = 0.0
        model.joint_stiffness.assign(k)
        model.joint_damping.assign(b)
        model.gravity.assign(np.zeros_like(saved["gravity"]))
        t_c = isolated_contact_duration(kd_ns_m, self.cfg.contact_ke_n_m, self.inertia.foot_mass_kg)
        n = min(self.max_steps, int(math.ceil(1.5 * t_c / self.cfg.dt_s)))
        v_td = 1.0
        q0, qd0 = self.touchdown_state(v_td)
        tape = wp.Tape()
        with tape:
            self.rollout(q0, qd0, n)
        out = self.states[n].joint_qd
        qd = out.numpy()
        seed = np.zeros(7, np.float32)
        seed[2] = seed[LEG_DOF] = 1.0 / v_td  # foot vertical velocity = vz_b + qdot_leg at zero tilt
        tape.backward(grads={out: wp.array(seed, dtype=float, device=self.device)})
        de_dkd = float(self.param_grads()[0])
        tape.zero()
        tape.reset()
        for name, value in saved.items():
            getattr(model, name).assign(value)
        foot_z = self.states[n].body_q.numpy()[self.foot][2]
        if foot_z - self.inertia.foot_radius_m <= 0.0:
            raise RuntimeError("isolated foot still in contact at the end of the restitution run")
        return float(qd[2] + qd[LEG_DOF]) / v_td, de_dkd


# ----------------------------------------------------------------------------------------------
# Experiments


def impact_point(sim: TouchdownSim, leg_k_n_m: float, v_td_m_s: float, fd_rel_step: float = 0.05) -> dict:
    """J_xi at one (leg stiffness, touchdown speed): tape, central FD, eq. (1); conditioning; timing."""
    cfg = sim.cfg
    _check_positive("leg stiffness", leg_k_n_m)
    _check_positive("touchdown velocity", v_td_m_s)
    kd0, m0 = cfg.contact_kd_ns_m, sim.nominal_body_mass_kg
    sim.set_params(kd0, m0, leg_k_n_m)
    t0 = time.perf_counter()
    jac_tape, qdot_plus = sim.qdot_jacobian(v_td_m_s)
    t_tape = time.perf_counter() - t0

    jac_fd = np.zeros((7, 2))
    for col, (p0, name) in enumerate(((kd0, "kd"), (m0, "m"))):
        h = fd_rel_step * p0
        outs = []
        for sign in (+1.0, -1.0):
            kd, m = (kd0 + sign * h, m0) if name == "kd" else (kd0, m0 + sign * h)
            sim.set_params(kd, m, leg_k_n_m)
            outs.append(sim.qdot_after(v_td_m_s))
        jac_fd[:, col] = (outs[0] - outs[1]) / (2.0 * h)
    sim.set_params(kd0, m0, leg_k_n_m)
    e_sim, de_sim_dkd = sim.isolated_foot_restitution(kd0)

    # eq. (1) at touchdown, e from the simulated isolated-foot contact; kd column through de_sim/dkd.
    m_f, ke = sim.inertia.foot_mass_kg, cfg.contact_ke_n_m
    e_iso = restitution_from_kd(kd0, ke, m_f)
    qdot_minus = np.array([0.0, 0.0, -v_td_m_s, 0.0, 0.0, 0.0, 0.0])
    jac_eq1 = saltation_jacobian(sim.inertia, e_sim, qdot_minus) * np.array([de_sim_dkd, 1.0])
    qdot_plus_eq1 = saltation_matrix(sim.inertia, e_sim) @ qdot_minus

    scale = np.array([kd0, m0]) / v_td_m_s  # relative sensitivity: d(qdot+/v_td) / d ln(xi)
    rel = jac_tape * scale

    def col_err(a: np.ndarray, b: np.ndarray) -> list[float]:
        return [float(np.linalg.norm(a[:, c] - b[:, c]) / max(np.linalg.norm(b[:, c]), 1e-30)) for c in range(2)]

    return {
        "leg_k_n_m": float(leg_k_n_m),
        "v_td_m_s": float(v_td_m_s),
        "qdot_plus": qdot_plus.tolist(),
        "qdot_plus_eq1": qdot_plus_eq1.tolist(),
        "J_tape": jac_tape.tolist(),
        "J_fd": jac_fd.tolist(),
        "J_eq1": jac_eq1.tolist(),
        "J_rel": rel.tolist(),
        "tape_vs_fd_rel_err": col_err(jac_tape, jac_fd),
        "tape_vs_eq1_rel_err": col_err(jac_tape, jac_eq1),
        "cond_J_rel": condition_number(rel),
        "cond_J_eq1_rel": condition_number(jac_eq1 * scale),
        "norm_J_rel": float(np.linalg.norm(rel, 2)),
        "e_iso": e_iso,
        "e_sim": e_sim,
        "de_sim_dkd": de_sim_dkd,
        "de_iso_dkd": drestitution_dkd(kd0, ke, m_f),
        "tape_time_s": t_tape,
    }


def impact_sweep(sim: TouchdownSim, leg_k_n_m: list[float], v_td_m_s: list[float]) -> list[dict]:
    """``impact_point`` on the grid leg_k x v_td."""
    return [impact_point(sim, k, v) for k in leg_k_n_m for v in v_td_m_s]


@dataclass
class IdentConfig:
    """Identification experiment (SI units)."""

    true_kd_ns_m: float = 8.0
    true_body_mass_kg: float = 0.095
    guess_kd_ns_m: float = 14.0
    guess_body_mass_kg: float = 0.075
    v_td_m_s: float = 2.0
    duration_s: float = 0.08
    sample_every: int = 4
    """Measurement every this many steps (4 x 0.25 ms = 1 kHz motion capture)."""
    noise_m: float = 1.0e-4
    """Gaussian noise std on every measured height [m] (0.1 mm, a good motion-capture system)."""
    seeds: list[int] = field(default_factory=lambda: [0])
    max_iter: int = 60
    foot_cut: bool = True
    """Fit foot heights only until the foot lands again (``foot_flight_weights``); False fits all samples."""
    stall_rtol: float = 1.0e-4
    """Stop when the best objective has not dropped by this fraction ..."""
    stall_evals: int = 4
    """... for this many evaluations in a row."""

    def validate(self) -> None:
        for name in (
            "true_kd_ns_m",
            "true_body_mass_kg",
            "guess_kd_ns_m",
            "guess_body_mass_kg",
            "v_td_m_s",
            "duration_s",
            "noise_m",
        ):
            _check_positive(name, getattr(self, name))
        if self.sample_every < 1 or self.max_iter < 1 or not self.seeds:
            raise ValueError("sample_every and max_iter must be >= 1 and seeds non-empty")


class _Stalled(Exception):
    """Raised from the objective to end L-BFGS-B once it only probes the float32 noise floor."""


class HeightFit:
    """Negative log-likelihood of measured body and foot heights and its tape gradient in (kd, m_b)."""

    def __init__(self, sim: TouchdownSim, icfg: IdentConfig):
        self.sim, self.icfg = sim, icfg
        self.n_steps = int(round(icfg.duration_s / sim.cfg.dt_s))
        self.sample_steps = list(range(icfg.sample_every, self.n_steps + 1, icfg.sample_every))
        self.bodies = wp.array([sim.body, sim.foot], dtype=int, device=sim.device)
        self.q0, self.qd0 = sim.touchdown_state(icfg.v_td_m_s)

    def heights(self, kd: float, mb: float) -> np.ndarray:
        """(samples, 2) body and foot COM heights [m] of the forward simulation."""
        self.sim.set_params(kd, mb)
        out = []

        def grab(i, s):
            if i in self._sample_set:
                out.append(s.body_q.numpy()[[self.sim.body, self.sim.foot], 2])

        self._sample_set = set(self.sample_steps)
        self.sim.rollout(self.q0, self.qd0, self.n_steps, on_step=grab)
        return np.array(out, np.float64)

    def loss_and_grad(self, kd: float, mb: float, z_meas: wp.array, weight: wp.array) -> tuple[float, np.ndarray]:
        """NLL and d NLL / d(kd, m_b) through the tape; z_meas, weight are (samples, 2) Warp arrays."""
        sim = self.sim
        sim.set_params(kd, mb)
        index = {s: k for k, s in enumerate(self.sample_steps)}
        inv_sigma = 1.0 / self.icfg.noise_m
        tape = wp.Tape()
        with tape:
            sim.loss.zero_()

            def add(i, s):
                k = index.get(i)
                if k is not None:
                    wp.launch(
                        height_loss_kernel,
                        dim=2,
                        inputs=[s.body_q, self.bodies, z_meas, weight, k, inv_sigma],
                        outputs=[sim.loss],
                        device=sim.device,
                    )

            sim.rollout(self.q0, self.qd0, self.n_steps, on_step=add)
        tape.backward(loss=sim.loss)
        value = float(sim.loss.numpy()[0])
        grad = sim.param_grads()
        tape.zero()
        tape.reset()
        return value, grad


def height_crlb(fit: HeightFit, xi: np.ndarray, noise_m: float, weight: np.ndarray, rel_step: float = 0.02) -> dict:
    """Cramer-Rao bound on the relative std of (kd, m_b) from the height measurements.

    Uses a central finite-difference Jacobian of the heights in ln(xi) (4 forward runs): the tape gives
    gradients of scalars, and one backward per measurement would cost more than this.
    """
    cols = []
    for i in range(2):
        h = rel_step * xi[i]
        outs = []
        for sign in (+1.0, -1.0):
            a = np.array(xi, dtype=np.float64)
            a[i] += sign * h
            outs.append(fit.heights(float(a[0]), float(a[1])).ravel())
        cols.append((outs[0] - outs[1]) / (2.0 * h) * xi[i])
    jac = np.stack(cols, axis=1)
    w = np.asarray(weight, np.float64).ravel()
    cov = np.linalg.inv(jac.T @ (w[:, None] * jac) / noise_m**2)
    std = np.sqrt(np.diag(cov))
    return {"kd": float(std[0]), "m_b": float(std[1]), "corr": float(cov[0, 1] / (std[0] * std[1]))}


def identify(sim: TouchdownSim, icfg: IdentConfig) -> dict:
    """Recover (kd, m_b) from noisy heights of a simulated touchdown+stance by L-BFGS with tape gradients.

    Truth: a forward run at (true_kd, true_m_b). Measurements: body and foot COM heights every
    ``sample_every`` steps plus N(0, noise^2). Unknowns theta = ln(xi / xi_guess), so both parameters
    have unit scale; the objective is the Gaussian negative log-likelihood divided by the sample count.
    """
    from scipy.optimize import minimize

    icfg.validate()
    fit = HeightFit(sim, icfg)
    z_true = fit.heights(icfg.true_kd_ns_m, icfg.true_body_mass_kg)
    guess = np.array([icfg.guess_kd_ns_m, icfg.guess_body_mass_kg])
    truth = np.array([icfg.true_kd_ns_m, icfg.true_body_mass_kg])
    n_meas = z_true.size
    runs = []
    for seed in icfg.seeds:
        rng = np.random.default_rng(seed)
        z_meas_np = z_true + rng.normal(0.0, icfg.noise_m, size=z_true.shape)
        z_meas = wp.array(z_meas_np.astype(np.float32), dtype=float, device=sim.device)
        weight_np = (
            foot_flight_weights(z_meas_np, sim.inertia.foot_radius_m) if icfg.foot_cut else np.ones_like(z_meas_np)
        )
        weight = wp.array(weight_np.astype(np.float32), dtype=float, device=sim.device)
        n_used = float(weight_np.sum())
        history = []
        best = {"f": math.inf, "theta": np.zeros(2), "stall": 0}
        t0 = time.perf_counter()

        def objective(theta, z_meas=z_meas, weight=weight, n_used=n_used, history=history, best=best):
            xi = guess * np.exp(theta)
            value, grad = fit.loss_and_grad(float(xi[0]), float(xi[1]), z_meas, weight)
            f = value / n_used
            history.append({"kd": float(xi[0]), "m_b": float(xi[1]), "nll_per_meas": f})
            if f < best["f"] * (1.0 - icfg.stall_rtol):
                best.update(f=f, theta=np.array(theta), stall=0)
            else:
                best["stall"] += 1
                if best["stall"] >= icfg.stall_evals:
                    raise _Stalled
            return f, grad * xi / n_used

        try:
            res = minimize(
                objective,
                np.zeros(2),
                jac=True,
                method="L-BFGS-B",
                bounds=[(-1.0, 1.0), (-1.0, 1.0)],
                options={"maxiter": icfg.max_iter, "ftol": 1e-9, "gtol": 1e-7},
            )
            message, converged = str(res.message), bool(res.success)
        except _Stalled:
            # The float32 objective is resolved to ~1e-7: once line searches stop finding decrease, stop.
            message, converged = f"no relative decrease > {icfg.stall_rtol:g} in {icfg.stall_evals} evaluations", True
        theta_hat = best["theta"]
        xi_hat = guess * np.exp(theta_hat)
        rel_err = (xi_hat - truth) / truth
        runs.append(
            {
                "seed": int(seed),
                "n_used": int(n_used),
                "foot_samples_used": int(weight_np[:, 1].sum()),
                "kd_hat": float(xi_hat[0]),
                "m_b_hat": float(xi_hat[1]),
                "rel_err_kd": float(rel_err[0]),
                "rel_err_m_b": float(rel_err[1]),
                "e_hat": restitution_from_kd(xi_hat[0], sim.cfg.contact_ke_n_m, sim.inertia.foot_mass_kg),
                "nll_per_meas": float(best["f"]),
                "residual_rms_m": float(np.sqrt(2.0 * best["f"]) * icfg.noise_m),
                "evaluations": len(history),
                "converged": converged,
                "message": message,
                "time_s": time.perf_counter() - t0,
                "history": history,
            }
        )
    w_true = foot_flight_weights(z_true, sim.inertia.foot_radius_m) if icfg.foot_cut else np.ones_like(z_true)
    crlb = height_crlb(fit, truth, icfg.noise_m, w_true)
    sim.set_params(sim.cfg.contact_kd_ns_m, sim.nominal_body_mass_kg)
    e_true = restitution_from_kd(icfg.true_kd_ns_m, sim.cfg.contact_ke_n_m, sim.inertia.foot_mass_kg)
    return {
        "config": asdict(icfg),
        "e_true": e_true,
        "n_measurements": int(n_meas),
        "n_steps": fit.n_steps,
        "z_true": z_true.tolist(),
        "runs": runs,
        "crlb_rel_std": crlb,
        "max_abs_rel_err_kd": max(abs(r["rel_err_kd"]) for r in runs),
        "max_abs_rel_err_m_b": max(abs(r["rel_err_m_b"]) for r in runs),
    }


def diagnostics(sim: TouchdownSim) -> dict:
    """The evidence behind three statements of docs/SENSITIVITY.md (all at the nominal kd, m_b).

    fd_steps: tape vs central FD with 2.5 % and 5 % steps and vs the slope of a cubic fit over
    +-10 % (8 points), for the two worst sweep columns: FD noise (k = 25, v = 0.5, m_b column) and a
    damper-switching kink (k = 3000, v = 0.5, kd column). foot_vz: the foot's vertical velocity at
    each step of the window for the latter. double_backward: the mass gradient of qdot_leg after a
    2-step touchdown from a first and a second backward pass over one tape. loss_steps: the
    noise-free NLL per sample along kd (true m_b) of the identification data, all samples and with
    the foot cut at re-landing.
    """
    kd0, m0, k_nom = sim.cfg.contact_kd_ns_m, sim.nominal_body_mass_kg, sim.nominal_leg_k_n_m
    out: dict = {"fd_steps": []}
    for k, v, col in ((25.0, 0.5, 1), (3000.0, 0.5, 0)):
        sim.set_params(kd0, m0, k)
        jac, _ = sim.qdot_jacobian(v)
        p0 = (kd0, m0)[col]
        rel = np.array([-0.1, -0.075, -0.05, -0.025, 0.025, 0.05, 0.075, 0.1])
        ys = []
        for r in rel:
            xi = [kd0, m0]
            xi[col] = p0 * (1.0 + r)
            sim.set_params(xi[0], xi[1], k)
            ys.append(sim.qdot_after(v))
        ys = np.array(ys)
        entry = {"leg_k_n_m": k, "v_td_m_s": v, "param": ("kd", "m_b")[col]}
        for row, name in ((2, "vz_b"), (LEG_DOF, "qd_leg")):
            entry[name] = {
                "tape": float(jac[row, col]),
                "fd_2.5pct": float((ys[4, row] - ys[3, row]) / (0.05 * p0)),
                "fd_5pct": float((ys[5, row] - ys[2, row]) / (0.1 * p0)),
                "cubic_fit": float(np.polyfit(rel * p0, ys[:, row], 3)[-2]),
            }
        out["fd_steps"].append(entry)
    sim.set_params(kd0, m0, 3000.0)
    q0, qd0 = sim.touchdown_state(0.5)
    foot_vz = []
    sim.rollout(q0, qd0, sim.window_steps, on_step=lambda i, s: foot_vz.append(float(s.body_qd.numpy()[sim.foot][2])))
    out["foot_vz_k3000_v0p5"] = foot_vz

    sim.set_params(kd0, m0, k_nom)
    q0, qd0 = sim.touchdown_state(1.0)
    tape = wp.Tape()
    with tape:
        sim.rollout(q0, qd0, 2)
    joint_qd = sim.states[2].joint_qd
    seed = np.zeros(7, np.float32)
    seed[LEG_DOF] = 1.0
    grads = []
    for _ in range(2):
        tape.backward(grads={joint_qd: wp.array(seed, dtype=float, device=sim.device)})
        grads.append(float(sim.param_grads()[1]))
        tape.zero()
    tape.reset()
    h = 0.05 * m0
    outs = []
    for sign in (1.0, -1.0):
        sim.set_params(kd0, m0 + sign * h)
        sim.rollout(q0, qd0, 2)
        outs.append(float(sim.states[2].joint_qd.numpy()[LEG_DOF]))
    sim.set_params(kd0, m0)
    out["double_backward"] = {
        "dqd_leg_dm_b_first": grads[0],
        "dqd_leg_dm_b_second": grads[1],
        "dqd_leg_dm_b_fd": (outs[0] - outs[1]) / (2.0 * h),
    }

    icfg = IdentConfig()
    fit = HeightFit(sim, icfg)
    z_true = fit.heights(icfg.true_kd_ns_m, icfg.true_body_mass_kg)
    w_cut = foot_flight_weights(z_true, sim.inertia.foot_radius_m)
    rows = []
    for kd in (7.95, 7.975, 8.0, 8.025):
        z = fit.heights(kd, icfg.true_body_mass_kg)
        rows.append(
            {
                "kd": kd,
                "nll_all": height_loss_np(z, z_true, icfg.noise_m) / z.size,
                "nll_cut": height_loss_np(z, z_true, icfg.noise_m, w_cut) / float(w_cut.sum()),
            }
        )
    out["loss_steps"] = rows
    sim.set_params(kd0, m0, k_nom)
    return out


def leg_spring_check(sim: TouchdownSim, v_td_m_s: float = 1.0, duration_s: float = 0.08) -> dict:
    """Check that the imported leg spring acts in Featherstone: peak stance compression vs a spring-mass.

    Reference: the body mass m_b on the leg spring k under gravity with the foot held on the ground,
    q_max = m g / k + sqrt((m g / k)^2 + m v^2 / k), reached at t = (pi/2 + atan(m g / (k v / omega))) / omega.
    The simulated foot bounces and sinks a little, so agreement within a few percent is expected.
    """
    k = float(sim.model.joint_stiffness.numpy()[LEG_DOF])
    m = float(sim.model.body_mass.numpy()[sim.body])
    g = float(-sim.model.gravity.numpy()[0][2])
    n = min(sim.max_steps, int(round(duration_s / sim.cfg.dt_s)))
    q0, qd0 = sim.touchdown_state(v_td_m_s)
    leg_q = []
    sim.rollout(q0, qd0, n, on_step=lambda i, s: leg_q.append(float(s.joint_q.numpy()[LEG_DOF + 1])))
    leg_q = np.array(leg_q)
    omega = math.sqrt(k / m)
    x_s = m * g / k
    q_max_ref = x_s + math.sqrt(x_s**2 + m * v_td_m_s**2 / k)
    t_max_ref = (0.5 * math.pi + math.atan(x_s * omega / v_td_m_s)) / omega
    i_max = int(np.argmax(leg_q))
    return {
        "leg_k_n_m": k,
        "body_mass_kg": m,
        "v_td_m_s": v_td_m_s,
        "q_max_sim_m": float(leg_q[i_max]),
        "q_max_spring_mass_m": q_max_ref,
        "t_max_sim_s": i_max * sim.cfg.dt_s,
        "t_max_spring_mass_s": t_max_ref,
        "peak_reached": bool(i_max < len(leg_q) - 1),
    }


QUICK = {"leg_k_n_m": [25.0, 75.0, 1000.0], "v_td_m_s": [1.0, 3.0], "seeds": [0], "id_duration_s": 0.06}
FULL = {
    "leg_k_n_m": [25.0, 50.0, 75.0, 150.0, 300.0, 600.0, 1000.0, 3000.0, 10000.0],
    "v_td_m_s": [0.5, 1.0, 2.0, 3.0],
    "seeds": [0, 1, 2, 3, 4],
    "id_duration_s": 0.08,
}


def study_settings(
    quick: bool = False,
    device: str = "cpu",
    leg_k_n_m: list[float] | None = None,
    v_td_m_s: list[float] | None = None,
    seeds: list[int] | None = None,
) -> tuple[list[float], list[float], list[int]]:
    """The sweep's stiffnesses, speeds and seeds (the preset's where None), checked; ValueError for a bad one."""
    preset = QUICK if quick else FULL
    leg_k_n_m = list(preset["leg_k_n_m"] if leg_k_n_m is None else leg_k_n_m)
    v_td_m_s = list(preset["v_td_m_s"] if v_td_m_s is None else v_td_m_s)
    seeds = list(preset["seeds"] if seeds is None else seeds)
    for k in leg_k_n_m:
        _check_positive("leg stiffness", k)
    for v in v_td_m_s:
        _check_positive("touchdown velocity", v)
    if not leg_k_n_m or not v_td_m_s or not seeds:
        raise ValueError("need at least one leg stiffness, one touchdown velocity and one seed")
    try:
        wp.get_device(device)
    except Exception as exc:  # Warp raises ValueError or RuntimeError depending on the identifier
        raise ValueError(f"unknown Warp device {device!r}: {exc}") from None
    return leg_k_n_m, v_td_m_s, seeds


def run_study(
    quick: bool = False,
    device: str = "cpu",
    leg_k_n_m: list[float] | None = None,
    v_td_m_s: list[float] | None = None,
    seeds: list[int] | None = None,
    log=print,
) -> dict:
    """The whole experiment: sweep J_xi over (k, v_td), gradient checks, eq. (1), identification."""
    preset = QUICK if quick else FULL
    leg_k_n_m, v_td_m_s, seeds = study_settings(quick, device, leg_k_n_m, v_td_m_s, seeds)
    t_start = time.perf_counter()
    cfg = ImpactConfig(device=device)
    icfg = IdentConfig(seeds=seeds, duration_s=preset["id_duration_s"])
    n_max = int(round(max(icfg.duration_s, 0.08) / cfg.dt_s))
    sim = TouchdownSim(cfg, max_steps=n_max)
    nominal_k = sim.nominal_leg_k_n_m
    e_sim, de_sim = sim.isolated_foot_restitution(cfg.contact_kd_ns_m)
    m_f = sim.inertia.foot_mass_kg
    restitution = {
        "kd_ns_m": cfg.contact_kd_ns_m,
        "contact_ke_n_m": cfg.contact_ke_n_m,
        "foot_mass_kg": m_f,
        "foot_radius_m": sim.inertia.foot_radius_m,
        "zeta": damping_ratio(cfg.contact_kd_ns_m, cfg.contact_ke_n_m, m_f),
        "e_closed_form": restitution_from_kd(cfg.contact_kd_ns_m, cfg.contact_ke_n_m, m_f),
        "e_sim": e_sim,
        "de_sim_dkd": de_sim,
        "de_closed_form_dkd": drestitution_dkd(cfg.contact_kd_ns_m, cfg.contact_ke_n_m, m_f),
        "isolated_contact_duration_s": isolated_contact_duration(cfg.contact_kd_ns_m, cfg.contact_ke_n_m, m_f),
    }
    log(f"restitution: e_sim={e_sim:.4f} (closed form {restitution['e_closed_form']:.4f}) at kd={cfg.contact_kd_ns_m}")
    sim.set_params(cfg.contact_kd_ns_m, sim.nominal_body_mass_kg, nominal_k)
    spring = leg_spring_check(sim)
    log(f"leg spring: q_max {spring['q_max_sim_m']:.4f} m (spring-mass {spring['q_max_spring_mass_m']:.4f} m)")

    sweep = []
    for k in leg_k_n_m:
        for v in v_td_m_s:
            row = impact_point(sim, k, v)
            sweep.append(row)
            log(
                f"k={k:7.1f} N/m v={v:.2f} m/s  cond={row['cond_J_rel']:8.2f}  "
                f"tape-vs-FD err kd {row['tape_vs_fd_rel_err'][0]:.2e} m {row['tape_vs_fd_rel_err'][1]:.2e}  "
                f"tape-vs-eq1 kd {row['tape_vs_eq1_rel_err'][0]:.3f}"
            )
    sim.set_params(cfg.contact_kd_ns_m, sim.nominal_body_mass_kg, nominal_k)

    window_check = []
    if not quick:
        long_window = TouchdownSim(ImpactConfig(device=device, window_s=6.0e-3), max_steps=32)
        v_ref = 1.0 if 1.0 in v_td_m_s else v_td_m_s[0]
        for k in leg_k_n_m:
            row = impact_point(long_window, k, v_ref)
            row["window_s"] = 6.0e-3
            window_check.append(row)
            log(f"window 6 ms k={k:.0f}: cond={row['cond_J_rel']:.2f}")

    dt_check = []
    if not quick:
        fine = TouchdownSim(ImpactConfig(device=device, dt_s=1.0e-4), max_steps=64)
        for k in (nominal_k, 1000.0):
            row = impact_point(fine, k, 1.0)
            row["dt_s"] = 1.0e-4
            dt_check.append(row)
            log(f"dt=0.1 ms k={k:.0f}: cond={row['cond_J_rel']:.2f} e_sim={row['e_sim']:.4f}")

    ident = identify(sim, icfg)
    log(
        f"identification: max |rel err| kd {ident['max_abs_rel_err_kd']:.4f}, m_b {ident['max_abs_rel_err_m_b']:.4f} "
        f"(CRLB std {ident['crlb_rel_std']['kd']:.4f}, {ident['crlb_rel_std']['m_b']:.4f})"
    )
    ident_noisy = ident_all = diag = None
    if not quick:
        noisy = IdentConfig(seeds=[0], duration_s=icfg.duration_s, noise_m=5.0e-4)
        ident_noisy = identify(sim, noisy)
        log("identification with all foot samples (no cut at re-landing)")
        ident_all = identify(sim, IdentConfig(seeds=seeds, duration_s=icfg.duration_s, foot_cut=False))
        log("diagnostics")
        diag = diagnostics(sim)
        log(f"identification at 0.5 mm noise: rel err kd {ident_noisy['runs'][0]['rel_err_kd']:.4f}")

    return {
        "mode": "quick" if quick else "full",
        "config": asdict(cfg),
        "definitions": {
            "qdot": list(QDOT_NAMES),
            "xi": ["contact damping kd [N s/m] (foot and ground)", "body mass m_b [kg]"],
            "qdot_plus": f"joint_qd {cfg.window_s * 1e3:.1f} ms after touchdown",
            "J_rel": "d(qdot+/v_td)/d ln(xi): columns scaled by nominal (kd, m_b), rows by 1/v_td",
            "cond": "sigma_max/sigma_min of J_rel (7x2)",
            "eq1": "Delta = I - M^-1 J_c^T Lambda (I+E) J_c with e = e_sim, kd column via de_sim/dkd",
        },
        "nominal": {"leg_k_n_m": nominal_k, "body_mass_kg": sim.nominal_body_mass_kg},
        "restitution": restitution,
        "leg_spring_check": spring,
        "sweep": sweep,
        "dt_check": dt_check,
        "window_check": window_check,
        "identification": ident,
        "identification_0p5mm": ident_noisy,
        "identification_all_samples": ident_all,
        "diagnostics": diag,
        "runtime_s": time.perf_counter() - t_start,
    }


def make_figures(results: dict, fig_dir: str | Path) -> list[str]:
    """Write sensitivity_condition.png, sensitivity_gradcheck.png and sensitivity_identification.png."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig_dir = Path(fig_dir)
    fig_dir.mkdir(parents=True, exist_ok=True)
    sweep = results["sweep"]
    vs = sorted({r["v_td_m_s"] for r in sweep})
    paths = []

    fig, ax = plt.subplots(1, 2, figsize=(10, 4))
    for v in vs:
        rows = sorted((r for r in sweep if r["v_td_m_s"] == v), key=lambda r: r["leg_k_n_m"])
        ax[0].loglog([r["leg_k_n_m"] for r in rows], [r["cond_J_rel"] for r in rows], "o-", label=f"v_td={v:g} m/s")
    wc = sorted(results.get("window_check") or [], key=lambda r: r["leg_k_n_m"])
    if wc:
        ax[0].loglog(
            [r["leg_k_n_m"] for r in wc],
            [r["cond_J_rel"] for r in wc],
            "k--",
            label=f"v_td={wc[0]['v_td_m_s']:g}, 6 ms window",
        )
    ax[0].axvline(results["nominal"]["leg_k_n_m"], color="0.6", ls=":", label="Table I k")
    ax[0].set_xlabel("leg stiffness k [N/m]")
    ax[0].set_ylabel(f"cond(J_xi), relative parameters, {results['config']['window_s'] * 1e3:g} ms window")
    ax[0].set_title("eq. (1) gives cond = inf (mass column 0)")
    ax[0].legend(fontsize=8)
    v_ref = 1.0 if 1.0 in vs else vs[0]
    rows = sorted((r for r in sweep if r["v_td_m_s"] == v_ref), key=lambda r: r["leg_k_n_m"])
    kk = [r["leg_k_n_m"] for r in rows]
    rel = [np.array(r["J_rel"]) for r in rows]
    ax[1].loglog(kk, [np.linalg.norm(j[:, 0]) for j in rel], "o-", label="|dqdot+/d ln kd| / v_td (tape)")
    ax[1].loglog(kk, [np.linalg.norm(j[:, 1]) for j in rel], "s-", label="|dqdot+/d ln m_b| / v_td (tape)")
    eq1 = [np.linalg.norm(np.array(r["J_eq1"])[:, 0]) * results["restitution"]["kd_ns_m"] / v_ref for r in rows]
    ax[1].loglog(kk, eq1, "k--", label="|dqdot+/d ln kd| / v_td, eq. (1)")
    ax[1].set_xlabel("leg stiffness k [N/m]")
    ax[1].set_ylabel("relative sensitivity")
    ax[1].set_title(f"J_xi columns at v_td = {v_ref:g} m/s")
    ax[1].legend(fontsize=8)
    fig.tight_layout()
    p = fig_dir / "sensitivity_condition.png"
    fig.savefig(p, dpi=120)
    plt.close(fig)
    paths.append(str(p))

    fig, ax = plt.subplots(figsize=(5, 4.5))
    for col, marker, name in ((0, "o", "d/d kd"), (1, "s", "d/d m_b")):
        t = np.concatenate([np.array(r["J_tape"])[:, col] for r in sweep])
        f = np.concatenate([np.array(r["J_fd"])[:, col] for r in sweep])
        keep = np.abs(f) > 1e-6
        ax.loglog(np.abs(f[keep]), np.abs(t[keep]), marker, mfc="none", label=name)
    lim = ax.get_xlim()
    ax.loglog(lim, lim, "k-", lw=0.8)
    ax.set_xlabel("|central finite difference|")
    ax.set_ylabel("|tape gradient|")
    worst = max(max(r["tape_vs_fd_rel_err"]) for r in sweep)
    ax.set_title(f"J_xi entries, all sweep points\nworst column error {worst:.1%}")
    ax.legend()
    fig.tight_layout()
    p = fig_dir / "sensitivity_gradcheck.png"
    fig.savefig(p, dpi=120)
    plt.close(fig)
    paths.append(str(p))

    ident = results["identification"]
    run = ident["runs"][0]
    cfg = ident["config"]
    z_true = np.array(ident["z_true"])
    t_ms = np.arange(1, len(z_true) + 1) * cfg["sample_every"] * results["config"]["dt_s"] * 1e3
    rng = np.random.default_rng(run["seed"])
    z_meas = z_true + rng.normal(0.0, cfg["noise_m"], size=z_true.shape)
    fig, ax = plt.subplots(1, 2, figsize=(10, 4))
    ax[0].plot(t_ms, z_meas[:, 0] * 1e3, ".", ms=3, color="C0", label="body z measured")
    ax[0].plot(t_ms, z_true[:, 0] * 1e3, "-", lw=1, color="C0", label="body z truth")
    foot_ax = ax[0].twinx()
    foot_ax.plot(t_ms, z_meas[:, 1] * 1e3, ".", ms=3, color="C3", label="foot z measured")
    foot_ax.plot(t_ms, z_true[:, 1] * 1e3, "-", lw=1, color="C3", label="foot z truth")
    foot_ax.set_ylabel("foot centre height [mm]", color="C3")
    used = foot_flight_weights(z_meas, results["restitution"].get("foot_radius_m", 0.01))[:, 1]
    if used.min() == 0.0:
        t_cut = t_ms[int(np.argmin(used))]
        foot_ax.axvspan(t_cut, t_ms[-1], color="C3", alpha=0.07, label="foot samples not fitted")
    ax[0].set_xlabel("time after touchdown [ms]")
    ax[0].set_ylabel("body COM height [mm]", color="C0")
    ax[0].set_title(f"touchdown at {cfg['v_td_m_s']} m/s, noise {cfg['noise_m'] * 1e3:g} mm, seed {run['seed']}")
    lines = ax[0].get_legend_handles_labels()
    foot_lines = foot_ax.get_legend_handles_labels()
    ax[0].legend(lines[0] + foot_lines[0], lines[1] + foot_lines[1], fontsize=8, loc="upper right")
    hist = run["history"]
    ax[1].plot([h["kd"] / cfg["true_kd_ns_m"] for h in hist], "o-", ms=3, label="kd / kd_true")
    ax[1].plot([h["m_b"] / cfg["true_body_mass_kg"] for h in hist], "s-", ms=3, label="m_b / m_b_true")
    ax[1].axhspan(0.98, 1.02, color="0.85", label="+-2%")
    ax[1].set_xlabel("objective evaluation (L-BFGS-B, tape gradient)")
    ax[1].set_ylabel("estimate / truth")
    ax[1].set_yscale("log")
    ax[1].set_ylim(0.2, 5.0)
    ax[1].legend(fontsize=8)
    ax[1].set_title(f"kd err {run['rel_err_kd']:+.2%}, m_b err {run['rel_err_m_b']:+.2%}")
    fig.tight_layout()
    p = fig_dir / "sensitivity_identification.png"
    fig.savefig(p, dpi=120)
    plt.close(fig)
    paths.append(str(p))
    return paths


def markdown_tables(results: dict) -> str:
    """The tables of docs/SENSITIVITY.md, rendered from a results dict (docs/sensitivity.json)."""
    sweep = results["sweep"]
    ks = sorted({r["leg_k_n_m"] for r in sweep})
    vs = sorted({r["v_td_m_s"] for r in sweep})
    by = {(r["leg_k_n_m"], r["v_td_m_s"]): r for r in sweep}
    out = ["cond(J_rel), rows leg stiffness k [N/m], columns touchdown speed v_td [m/s]:", ""]
    out.append("| k \\ v_td | " + " | ".join(f"{v:g}" for v in vs) + " |")
    out.append("|---" * (len(vs) + 1) + "|")
    for k in ks:
        out.append(f"| {k:g} | " + " | ".join(f"{by[(k, v)]['cond_J_rel']:.1f}" for v in vs) + " |")
    v_ref = 1.0 if 1.0 in vs else vs[0]
    out += [
        "",
        f"Per stiffness at v_td = {v_ref:g} m/s (J_rel columns: d(qdot+/v_td)/d ln kd, d(qdot+/v_td)/d ln m_b):",
        "",
    ]
    out.append(
        "| k [N/m] | qdot+ vz_b, qd_leg [m/s] | kd column (vz_b, qd_leg) | m_b column (vz_b, qd_leg) | cond | "
        "tape vs FD err kd / m_b | tape vs eq. (1) err, kd column |"
    )
    out.append("|---|---|---|---|---|---|---|")
    for k in ks:
        r = by[(k, v_ref)]
        j = np.array(r["J_rel"])
        q = r["qdot_plus"]
        fd = r["tape_vs_fd_rel_err"]
        out.append(
            f"| {k:g} | {q[2]:.3f}, {q[6]:.3f} | {j[2, 0]:+.4f}, {j[6, 0]:+.4f} | {j[2, 1]:+.4f}, {j[6, 1]:+.4f} | "
            f"{r['cond_J_rel']:.1f} | {fd[0]:.1%} / {fd[1]:.1%} | {r['tape_vs_eq1_rel_err'][0]:.1%} |"
        )
    worst = max(sweep, key=lambda r: max(r["tape_vs_fd_rel_err"]))
    out += [
        "",
        f"Worst tape-vs-FD column error over all {len(sweep)} points: {max(worst['tape_vs_fd_rel_err']):.1%} "
        f"(k = {worst['leg_k_n_m']:g} N/m, v_td = {worst['v_td_m_s']:g} m/s); median "
        f"{np.median([max(r['tape_vs_fd_rel_err']) for r in sweep]):.2%}.",
    ]
    for name, rows in (("window_check", results.get("window_check")), ("dt_check", results.get("dt_check"))):
        if rows:
            out += ["", f"{name}:", "", "| k [N/m] | window [ms] | dt [ms] | cond | e_sim | kd col | m_b col |"]
            out.append("|---|---|---|---|---|---|---|")
            for r in rows:
                j = np.array(r["J_rel"])
                out.append(
                    f"| {r['leg_k_n_m']:g} | {r.get('window_s', results['config']['window_s']) * 1e3:g} | "
                    f"{r.get('dt_s', results['config']['dt_s']) * 1e3:g} | {r['cond_J_rel']:.1f} | {r['e_sim']:.3f} | "
                    f"{np.linalg.norm(j[:, 0]):.4f} | {np.linalg.norm(j[:, 1]):.4f} |"
                )
    for name in ("identification", "identification_0p5mm", "identification_all_samples"):
        ident = results.get(name)
        if not ident:
            continue
        c = ident["config"]
        out += [
            "",
            f"{name}: truth kd = {c['true_kd_ns_m']:g} N s/m (e_closed_form = {ident['e_true']:.3f}), "
            f"m_b = {c['true_body_mass_kg']:g} kg; guess kd = {c['guess_kd_ns_m']:g}, "
            f"m_b = {c['guess_body_mass_kg']:g}; "
            f"v_td = {c['v_td_m_s']:g} m/s, {c['duration_s'] * 1e3:g} ms, noise {c['noise_m'] * 1e3:g} mm; "
            f"CRLB rel. std kd {ident['crlb_rel_std']['kd']:.2%}, m_b {ident['crlb_rel_std']['m_b']:.3%}",
            "",
            "| seed | kd_hat | rel err kd | m_b_hat [kg] | rel err m_b | evaluations | time [s] |",
            "|---|---|---|---|---|---|---|",
        ]
        for r in ident["runs"]:
            out.append(
                f"| {r['seed']} | {r['kd_hat']:.4f} | {r['rel_err_kd']:+.2%} | {r['m_b_hat']:.5f} | "
                f"{r['rel_err_m_b']:+.3%} | {r['evaluations']} | {r['time_s']:.1f} |"
            )
    diag = results.get("diagnostics")
    if diag:
        out += ["", "diagnostics, finite-difference step study (J_xi entries):", ""]
        out.append("| k [N/m] | v_td | param | entry | tape | FD 2.5 % | FD 5 % | cubic fit +-10 % |")
        out.append("|---|---|---|---|---|---|---|---|")
        for e in diag["fd_steps"]:
            for name in ("vz_b", "qd_leg"):
                d = e[name]
                out.append(
                    f"| {e['leg_k_n_m']:g} | {e['v_td_m_s']:g} | {e['param']} | {name} | {d['tape']:+.5f} | "
                    f"{d['fd_2.5pct']:+.5f} | {d['fd_5pct']:+.5f} | {d['cubic_fit']:+.5f} |"
                )
        vz = ", ".join(f"{v:+.4f}" for v in diag["foot_vz_k3000_v0p5"])
        out += ["", f"foot vz [m/s] per step, k = 3000 N/m, v_td = 0.5 m/s: {vz}"]
        db = diag["double_backward"]
        out += [
            "",
            f"double backward, d qd_leg / d m_b after 2 steps: first {db['dqd_leg_dm_b_first']:.5f}, "
            f"second {db['dqd_leg_dm_b_second']:.5f}, FD {db['dqd_leg_dm_b_fd']:.5f}",
            "",
            "| kd | " + " | ".join(f"{r['kd']:g}" for r in diag["loss_steps"]) + " |",
            "|---" * (len(diag["loss_steps"]) + 1) + "|",
            "| NLL/sample, all samples | " + " | ".join(f"{r['nll_all']:.4f}" for r in diag["loss_steps"]) + " |",
            "| NLL/sample, foot cut | " + " | ".join(f"{r['nll_cut']:.4f}" for r in diag["loss_steps"]) + " |",
        ]
    return "\n".join(out) + "\n"


# ---------------------------------------------------------------------------------------------- CLI

FIGURE_NAMES = ("sensitivity_condition.png", "sensitivity_gradcheck.png", "sensitivity_identification.png")
"""What :func:`make_figures` writes into the figure folder."""
DEFAULT_OUT = REPO_ROOT / "out" / "sensitivity"
"""Default outputs (a smoke run never replaces the committed docs/sensitivity.json and docs/figures/)."""


class SensitivityError(ValueError):
    """A user error: printed as one line, exit status 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, no usage block
        print(f"error: {message}", file=sys.stderr)
        raise SystemExit(2)


@dataclass
class SensitivityArgs:
    """What one ``scripts/sensitivity.py`` call does."""

    quick: bool = False
    """3 stiffnesses x 2 speeds, one identification seed (< 1 min)."""
    device: str = "cpu"
    stiffness: list[float] | None = None
    """Leg stiffnesses [N/m] (override the preset)."""
    velocity: list[float] | None = None
    """Touchdown speeds [m/s] (override the preset)."""
    seeds: list[int] | None = None
    """Identification noise seeds (override the preset)."""
    json: Path = DEFAULT_OUT / "sensitivity.json"
    """Results JSON; the committed one is docs/sensitivity.json (pass it explicitly, with --overwrite)."""
    fig_dir: Path = DEFAULT_OUT / "figures"
    """Folder of the three figures; the committed ones are in docs/figures."""
    tables: Path | None = None
    """Print the markdown tables of an existing results JSON and exit (writes nothing)."""
    overwrite: bool = False
    """Replace an existing results JSON and figures; without it they are refused."""


def parse_args(argv: list[str] | None = None) -> SensitivityArgs:
    d = SensitivityArgs()
    p = _Parser(description="Impact sensitivity J_xi = d qdot+/d(kd, m_b) of the hopper and parameter identification.")
    p.add_argument("--quick", action="store_true", help="small sweep and one identification seed (< 1 min)")
    p.add_argument("--device", default=d.device, help="Warp device (default cpu)")
    p.add_argument("--stiffness", type=float, nargs="+", help="leg stiffnesses [N/m] (overrides the preset)")
    p.add_argument("--velocity", type=float, nargs="+", help="touchdown speeds [m/s] (overrides the preset)")
    p.add_argument("--seeds", type=int, nargs="+", help="identification noise seeds (overrides the preset)")
    p.add_argument("--json", type=Path, help="output JSON (default: sensitivity.json in a new out/sensitivity/<time>/)")
    p.add_argument("--fig-dir", type=Path, help="figure folder (default: figures/ in that same new folder)")
    p.add_argument("--tables", type=Path, metavar="JSON", help="print the markdown tables of a results JSON and exit")
    p.add_argument("--overwrite", action="store_true", help="replace the JSON and figures if they exist")
    a = p.parse_args(argv)
    from hopnewton.outputs import fresh_dir

    run_dir = fresh_dir(DEFAULT_OUT) if a.json is None or a.fig_dir is None else None
    json_path = a.json if a.json is not None else run_dir / "sensitivity.json"
    fig_dir = a.fig_dir if a.fig_dir is not None else run_dir / "figures"
    return SensitivityArgs(
        a.quick, a.device, a.stiffness, a.velocity, a.seeds, json_path, fig_dir, a.tables, a.overwrite
    )


def check_outputs(args: SensitivityArgs) -> None:
    """The JSON and the figures can be written, and are absent unless ``--overwrite``; before the study runs."""
    from hopnewton.outputs import OutputError, check_output_dir, check_output_file

    try:
        check_output_file(args.json, args.overwrite, "--json")
        check_output_dir(args.fig_dir, overwrite=True, flag="--fig-dir")  # a shared figure folder may hold others
        for name in FIGURE_NAMES:
            check_output_file(args.fig_dir / name, args.overwrite, "--fig-dir")
    except OutputError as exc:
        raise SensitivityError(str(exc)) from None


def main(argv: list[str] | None = None) -> int:
    from hopnewton.cli import run_cli

    def body() -> None:
        args = parse_args(argv)
        wp.config.log_level = wp.LOG_WARNING  # no init banner or per-module load lines
        if args.tables:
            try:
                print(markdown_tables(json.loads(Path(args.tables).read_text())), end="")
            except (OSError, ValueError, KeyError, TypeError) as exc:
                raise SensitivityError(f"cannot read results {args.tables}: {exc}") from None
            return
        try:
            study_settings(args.quick, args.device, args.stiffness, args.velocity, args.seeds)
        except ValueError as exc:
            raise SensitivityError(str(exc)) from None
        check_outputs(args)
        try:
            results = run_study(args.quick, args.device, args.stiffness, args.velocity, args.seeds)
        except ValueError as exc:
            raise SensitivityError(str(exc)) from None
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(results, indent=1) + "\n")
        for path in make_figures(results, args.fig_dir):
            print(f"wrote {path}")
        print(f"wrote {args.json} ({results['runtime_s']:.1f} s)")

    return run_cli(body, (SensitivityError,))
