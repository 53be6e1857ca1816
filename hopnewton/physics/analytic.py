"""Closed-form references for the passive leg, used by the physics tests and docs.

Stance model: after touchdown the foot is at rest on the ground and the body (mass m_b) rides the
leg spring-damper under gravity; x is the compression [m]:

    m_b x'' + b x' + k x = m_b g,    x(0) = 0,  x'(0) = v_td (downward touchdown speed > 0)

Underdamped solution with w = sqrt(k/m_b), zeta = b / (2 sqrt(k m_b)), w_d = w sqrt(1 - zeta^2),
x_s = m_b g / k:   x(t) = x_s + exp(-zeta w t) (A cos w_d t + B sin w_d t), A = -x_s,
B = (v_td - zeta w x_s) / w_d. Stance ends when the leg is back at its rest length (x = 0).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hopnewton import G


@dataclass(frozen=True)
class StanceSolution:
    duration_s: float
    max_compression_m: float
    liftoff_speed_m_s: float


def spring_mass_stance(body_mass_kg: float, k_n_m: float, b_ns_m: float, v_td_m_s: float, g: float = G):
    """Stance duration, peak compression and body speed at liftoff of the damped spring-mass stance."""
    w = math.sqrt(k_n_m / body_mass_kg)
    zeta = b_ns_m / (2.0 * math.sqrt(k_n_m * body_mass_kg))
    if zeta >= 1.0:
        raise ValueError("the leg must be underdamped")
    wd = w * math.sqrt(1.0 - zeta**2)
    xs = body_mass_kg * g / k_n_m
    a, bb = -xs, (v_td_m_s - zeta * w * xs) / wd

    def x(t):
        return xs + np.exp(-zeta * w * t) * (a * np.cos(wd * t) + bb * np.sin(wd * t))

    def xd(t):
        e = np.exp(-zeta * w * t)
        return e * ((-zeta * w * a + wd * bb) * np.cos(wd * t) + (-zeta * w * bb - wd * a) * np.sin(wd * t))

    # The first return to x = 0 lies in (pi / wd, 2 pi / wd); bisect on the sign change.
    lo, hi = 0.5 * math.pi / wd, 2.0 * math.pi / wd
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if x(mid) > 0.0:
            lo = mid
        else:
            hi = mid
    t_end = 0.5 * (lo + hi)
    ts = np.linspace(0.0, t_end, 20001)
    return StanceSolution(duration_s=t_end, max_compression_m=float(x(ts).max()), liftoff_speed_m_s=float(-xd(t_end)))
