"""Closed forms of the touchdown: the penalty contact's restitution and duration, and the paper's saltation matrix
(eq. (1)) with its Jacobian in xi = [e, m]."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


def _check_positive(name: str, value: float) -> float:
    value = float(value)
    if not (math.isfinite(value) and value > 0.0):
        raise ValueError(f"{name} must be a positive finite number, got {value}")
    return value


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
