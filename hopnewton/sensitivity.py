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

import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import warp as wp

from hopnewton import DEFAULT_ASSET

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
def height_residual_sq(z_sim: float, z_meas: float, inv_sigma: float) -> float:
    """0.5 ((z_sim - z_meas) / sigma)^2: one measurement's negative log-likelihood [dimensionless]."""
    r = (z_sim - z_meas) * inv_sigma
    return 0.5 * r * r


@wp.kernel
def height_loss_kernel(
    body_q: wp.array[wp.transform],
    body_index: wp.array[int],
    z_meas: wp.array2d[float],
    sample: int,
    inv_sigma: float,
    loss: wp.array[float],
):
    """Adds the residuals of the heights z [m] of bodies ``body_index`` to loss[0]; z_meas is (samples, bodies)."""
    i = wp.tid()
    z = wp.transform_get_translation(body_q[body_index[i]])[2]
    wp.atomic_add(loss, 0, height_residual_sq(z, z_meas[sample, i], inv_sigma))


def height_loss_np(z_sim: np.ndarray, z_meas: np.ndarray, sigma: float) -> float:
    """Float64 reference of the summed ``height_loss_kernel`` over samples and bodies."""
    r = (np.asarray(z_sim, np.float64) - np.asarray(z_meas, np.float64)) / sigma
    return float(0.5 * np.sum(r * r))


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
        """Tape J_xi = d qdot+/d(kd, m_b), shape (7, 2), and qdot+ (7,). One backward pass per row."""
        q0, qd0 = self.touchdown_state(v_td_m_s)
        tape = wp.Tape()
        with tape:
            self.rollout(q0, qd0, self.window_steps)
        out = self.states[self.window_steps].joint_qd
        qdot_plus = out.numpy().astype(np.float64)
        jac = np.zeros((7, 2))
        for row in range(7):
            seed = np.zeros(7, np.float32)
            seed[row] = 1.0
            tape.backward(grads={out: wp.array(seed, dtype=float, device=self.device)})
            jac[row] = self.param_grads()
            tape.zero()
        tape.reset()
        return jac, qdot_plus

    def foot_rebound_restitution(self, v_td_m_s: float, max_s: float = 0.01) -> float:
        """Measured e: foot vertical speed when it first leaves the ground, over v_td (coupled to the leg)."""
        q0, qd0 = self.touchdown_state(v_td_m_s)
        n = min(self.max_steps, int(round(max_s / self.cfg.dt_s)))
        r = self.inertia.foot_radius_m
        result = {"e": math.nan}

        def check(i, s):
            if i > 0 and math.isnan(result["e"]):
                z = s.body_q.numpy()[self.foot][2]
                if z - r > 0.0:
                    result["e"] = float(s.body_qd.numpy()[self.foot][2]) / v_td_m_s

        self.rollout(q0, qd0, n, on_step=check)
        return result["e"]


# ----------------------------------------------------------------------------------------------
# Experiments


def impact_point(sim: TouchdownSim, leg_k_n_m: float, v_td_m_s: float, fd_rel_step: float = 0.01) -> dict:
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
    e_meas = sim.foot_rebound_restitution(v_td_m_s)

    # eq. (1) with e from the penalty-law closed form on the foot; kd column through de/dkd.
    m_f, ke = sim.inertia.foot_mass_kg, cfg.contact_ke_n_m
    e_iso = restitution_from_kd(kd0, ke, m_f)
    qdot_minus = np.array([0.0, 0.0, -v_td_m_s, 0.0, 0.0, 0.0, 0.0])
    jac_eq1_e = saltation_jacobian(sim.inertia, e_iso, qdot_minus)
    jac_eq1 = jac_eq1_e * np.array([drestitution_dkd(kd0, ke, m_f), 1.0])
    qdot_plus_eq1 = saltation_matrix(sim.inertia, e_iso) @ qdot_minus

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
        "e_measured_foot": e_meas,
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
    v_td_m_s: float = 1.5
    duration_s: float = 0.08
    sample_every: int = 4
    """Measurement every this many steps (4 x 0.25 ms = 1 kHz motion capture)."""
    noise_m: float = 5.0e-4
    """Gaussian noise std on every measured height [m]."""
    seeds: list[int] = field(default_factory=lambda: [0])
    max_iter: int = 60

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

    def loss_and_grad(self, kd: float, mb: float, z_meas: wp.array) -> tuple[float, np.ndarray]:
        """NLL and d NLL / d(kd, m_b) through the tape."""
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
                        inputs=[s.body_q, self.bodies, z_meas, k, inv_sigma],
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
        history = []
        t0 = time.perf_counter()

        def objective(theta: np.ndarray) -> tuple[float, np.ndarray]:
            xi = guess * np.exp(theta)
            value, grad = fit.loss_and_grad(float(xi[0]), float(xi[1]), z_meas)
            history.append({"kd": float(xi[0]), "m_b": float(xi[1]), "nll_per_meas": value / n_meas})
            return value / n_meas, grad * xi / n_meas

        res = minimize(
            objective,
            np.zeros(2),
            jac=True,
            method="L-BFGS-B",
            options={"maxiter": icfg.max_iter, "ftol": 1e-12, "gtol": 1e-8},
        )
        xi_hat = guess * np.exp(res.x)
        rel_err = (xi_hat - truth) / truth
        runs.append(
            {
                "seed": int(seed),
                "kd_hat": float(xi_hat[0]),
                "m_b_hat": float(xi_hat[1]),
                "rel_err_kd": float(rel_err[0]),
                "rel_err_m_b": float(rel_err[1]),
                "e_hat": restitution_from_kd(xi_hat[0], sim.cfg.contact_ke_n_m, sim.inertia.foot_mass_kg),
                "nll_per_meas": float(res.fun),
                "residual_rms_m": float(np.sqrt(2.0 * res.fun) * icfg.noise_m),
                "evaluations": len(history),
                "iterations": int(res.nit),
                "converged": bool(res.success),
                "message": str(res.message),
                "time_s": time.perf_counter() - t0,
                "history": history,
            }
        )
    sim.set_params(sim.cfg.contact_kd_ns_m, sim.nominal_body_mass_kg)
    e_true = restitution_from_kd(icfg.true_kd_ns_m, sim.cfg.contact_ke_n_m, sim.inertia.foot_mass_kg)
    return {
        "config": asdict(icfg),
        "e_true": e_true,
        "n_measurements": int(n_meas),
        "n_steps": fit.n_steps,
        "z_true": z_true.tolist(),
        "runs": runs,
        "max_abs_rel_err_kd": max(abs(r["rel_err_kd"]) for r in runs),
        "max_abs_rel_err_m_b": max(abs(r["rel_err_m_b"]) for r in runs),
    }
