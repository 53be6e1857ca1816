"""Differentiable touchdowns of the USD hopper (Featherstone on a ``wp.Tape``): J_xi against finite differences and
eq. (1), and the physics diagnostics of the study."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import warp as wp

from hopnewton import DEFAULT_ASSET
from hopnewton.physics.asset import BODY_PATH, FOOT_COLLIDER_PATH, FOOT_PATH
from hopnewton.tools.sensitivity.contact import (
    HopperInertia,
    _check_positive,
    condition_number,
    drestitution_dkd,
    isolated_contact_duration,
    restitution_from_kd,
    saltation_jacobian,
    saltation_matrix,
)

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
