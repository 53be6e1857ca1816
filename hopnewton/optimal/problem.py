"""The periodic-hop trajectory optimization: decision vector, initial guess, bounds, penalty weights, L-BFGS-B with
a penalty continuation on the tape gradient, and the gradient check against finite differences."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from hopnewton import G
from hopnewton.optimal.kernels import N_RESIDUALS, N_STATE, RESIDUAL_NAMES
from hopnewton.optimal.tape import CONTROL_MS, MOTOR_DT_S, HopTape, TapeConfig

RESIDUAL_SCALES = np.array([0.005, 0.05, 0.05, 0.03, 0.3, 0.003, 0.05, 0.01, 0.01, 0.02])
"""What counts as one unit of each residual (RESIDUAL_NAMES): 5 mm of apex height, 0.05 m/s, 0.03 rad, ..."""
STATE_SCALES = np.array([1.0, 10.0, 1.0, 1.0, 1.0])
"""Optimizer units of the apex state (pitch [rad], pitch rate [10 rad/s], v_x [m/s], rotor speeds [omega_max])."""
STATE_BOUNDS = ((-1.0, 1.0), (-3.0, 3.0), (-1.0, 4.0), (0.0, 1.0), (0.0, 1.0))
TILT_WEIGHT = 1.0e4
"""Path penalty weight per unit of penalty weight mu: (cos 1 rad - R_zz)^2 integrated over the hop [s]."""


@dataclass
class SolveConfig:
    """How one hop is optimized."""

    penalties: tuple[float, ...] = (0.3, 3.0, 30.0, 300.0)
    """Penalty continuation: mu [W] per unit residual^2 (RESIDUAL_SCALES), one L-BFGS-B run each."""
    max_iter: int = 120
    """L-BFGS-B iterations per penalty stage."""
    adam_steps: int = 60
    """Projected Adam steps taken where L-BFGS-B's line search fails at once."""
    adam_lr: float = 3.0e-3
    """Their step size, in optimizer units (throttle sqrt, rad, 10 rad/s, m/s, omega_max)."""
    stall_rounds: int = 0
    """Also where L-BFGS-B stops after fewer than 2 iterations *claiming* convergence (the relative reduction of a
    float32 loss falls below its tolerance) with the hop not periodic: up to this many rounds of Adam steps and a
    fresh L-BFGS-B (0: only where the line search fails, the behaviour of the first grid)."""
    tape: TapeConfig = field(default_factory=TapeConfig)


def passive_period_s(z_m: float, asset=None) -> float:
    """A hop period to start from [s]: two ballistic falls from the apex to the touchdown height, plus the stance
    of the body on the leg spring at that touchdown speed (``hopnewton.analytic.spring_mass_stance``).

    The touchdown height is the body's with the foot on the ground and the leg at rest (0.13 m); the forward speed
    does not enter.
    """
    from hopnewton import DEFAULT_ASSET
    from hopnewton.analytic import spring_mass_stance
    from hopnewton.model import read_asset

    a = asset or read_asset(DEFAULT_ASSET)
    v_td = math.sqrt(2.0 * G * max(z_m - a.leg_rest_length_m - a.foot_radius_m, 0.01))
    stance = spring_mass_stance(a.body_mass_kg, a.leg_stiffness_n_m, a.leg_damping_ns_m, v_td)
    return 2.0 * v_td / G + stance.duration_s


def control_steps(period_s: float) -> int:
    return max(4, int(round(period_s / (CONTROL_MS * MOTOR_DT_S))))


def neutral_lean_rad(vx_m_s: float, stance_s: float = 0.118, leg_m: float = 0.13) -> float:
    """Apex pitch that puts the foot at Raibert's neutral point, v_x T_stance / 2 ahead of the body at touchdown.

    Negative: the leg points forward and down when the body pitches back. Capped at 0.6 rad.
    """
    return -math.asin(min(0.6, vx_m_s * stance_s / (2.0 * leg_m)))


def initial_guess(n_ctrl: int, z_m: float, vx_m_s: float) -> np.ndarray:
    """Optimizer units: a stance thrust pulse on both rotor pairs, leaning back to the neutral point."""
    s = np.full((2, n_ctrl), 0.05)
    t = (np.arange(n_ctrl) + 0.5) / n_ctrl
    stance = np.abs(t - 0.5) < 0.1
    s[:, stance] = 0.45
    state = np.array([neutral_lean_rad(vx_m_s), 0.0, vx_m_s, 0.1, 0.1]) / STATE_SCALES
    return np.concatenate([s.ravel(), state])


def warm_start(x: np.ndarray, n_from: int, vx_from: float, n_to: int, vx_to: float) -> np.ndarray:
    """A solution at (n_from, vx_from) as the start at (n_to, vx_to): throttles resampled in phase, apex speed set,
    apex pitch and pitch rate scaled with the neutral-point lean."""
    x0 = resample(x, n_from, n_to)
    lean_from, lean_to = neutral_lean_rad(vx_from), neutral_lean_rad(vx_to)
    if abs(lean_from) > 1e-6:
        x0[2 * n_to : 2 * n_to + 2] *= lean_to / lean_from
    else:
        x0[2 * n_to : 2 * n_to + 2] = [lean_to / STATE_SCALES[0], 0.0]
    x0[2 * n_to + 2] = vx_to / STATE_SCALES[2]
    return x0


def resample(x: np.ndarray, n_from: int, n_to: int) -> np.ndarray:
    """An optimizer vector of ``n_from`` control steps on ``n_to`` (linear in phase), for warm starts."""
    s = x[: 2 * n_from].reshape(2, n_from)
    t_from = (np.arange(n_from) + 0.5) / n_from
    t_to = (np.arange(n_to) + 0.5) / n_to
    s_to = np.stack([np.interp(t_to, t_from, row) for row in s])
    return np.concatenate([s_to.ravel(), x[2 * n_from :]])


def bounds(n_ctrl: int) -> list[tuple[float, float]]:
    return [(0.0, 1.0)] * (2 * n_ctrl) + list(STATE_BOUNDS)


def to_params(x: np.ndarray, n_ctrl: int) -> np.ndarray:
    """Optimizer units -> the tape's params (s = sqrt(throttle), then the apex state in SI units)."""
    p = np.array(x, np.float64)
    p[2 * n_ctrl :] *= STATE_SCALES
    return p


def weights(mu: float) -> np.ndarray:
    return np.concatenate([mu / RESIDUAL_SCALES**2, [mu * TILT_WEIGHT]])


def throttles(x: np.ndarray, n_ctrl: int, rotor_group: np.ndarray) -> np.ndarray:
    """(n_ctrl, 4) throttles u = s^2 of the four rotors (rotor_group: 0 front, 1 back)."""
    s = np.clip(x[: 2 * n_ctrl].reshape(2, n_ctrl), 0.0, 1.0)
    return (s**2)[np.asarray(rotor_group)].T


@dataclass
class HopSolution:
    """An optimized hop: its command, its period, the optimizer vector and what the tape says of it."""

    vx_cmd_m_s: float
    z_m: float
    n_ctrl: int
    x: np.ndarray
    mean_power_w: float
    residual: np.ndarray
    penalty: float
    loss: float
    evaluations: int
    runtime_s: float
    history: list = field(default_factory=list)

    @property
    def period_s(self) -> float:
        return self.n_ctrl * CONTROL_MS * MOTOR_DT_S

    def scaled_residual(self) -> np.ndarray:
        return self.residual / RESIDUAL_SCALES

    def to_json(self) -> dict:
        return {
            "vx_cmd_m_s": self.vx_cmd_m_s,
            "z_m": self.z_m,
            "period_s": self.period_s,
            "n_ctrl": self.n_ctrl,
            "mean_power_w": self.mean_power_w,
            "residual": dict(zip(RESIDUAL_NAMES, self.residual.tolist(), strict=True)),
            "max_scaled_residual": float(np.max(np.abs(self.scaled_residual()))),
            "tilt_penalty": self.penalty,
            "evaluations": self.evaluations,
            "runtime_s": self.runtime_s,
            "x": self.x.tolist(),
        }


def solve(tape: HopTape, x0: np.ndarray, cfg: SolveConfig | None = None, log=None) -> HopSolution:
    """Minimize mean electrical power + penalties over one hop by L-BFGS-B on the tape gradient."""
    from scipy.optimize import minimize

    cfg = cfg or SolveConfig()
    n = tape.n_ctrl
    x = np.clip(np.asarray(x0, np.float64), *np.array(bounds(n)).T)
    count = [0]
    t0 = time.perf_counter()
    history = []
    for mu in cfg.penalties:
        w = weights(mu)

        def fun(xv, w=w):
            count[0] += 1
            loss, grad_p = tape.evaluate(to_params(xv, n), w)
            grad = grad_p.copy()
            grad[2 * n :] *= STATE_SCALES
            if not (math.isfinite(loss) and np.all(np.isfinite(grad))):
                return 1.0e6, np.zeros_like(xv)  # a diverged rollout: L-BFGS-B backtracks from it
            return loss, grad

        res = minimize(fun, x, jac=True, method="L-BFGS-B", bounds=bounds(n), options={"maxiter": cfg.max_iter})
        rounds = 0
        while res.nit < 2 and (rounds == 0 and not res.success or rounds < cfg.stall_rounds and _open(tape, res.x, w)):
            # the line search failed at once, or stalled: the loss has kinks (contact switches) and is float32, so
            # take projected Adam steps down the gradient, then let L-BFGS-B start afresh from there
            x_adam = adam(fun, res.x, bounds(n), cfg.adam_steps, cfg.adam_lr)
            res = minimize(
                fun, x_adam, jac=True, method="L-BFGS-B", bounds=bounds(n), options={"maxiter": cfg.max_iter}
            )
            rounds += 1
        x = res.x
        tape.evaluate(to_params(x, n), w)
        out = tape.readout()
        p_mean = out["energy_j"] / tape.period_s
        worst = float(np.max(np.abs(out["residual"] / RESIDUAL_SCALES)))
        history.append({"mu": mu, "loss": float(res.fun), "mean_power_w": p_mean, "max_scaled_residual": worst})
        if log is not None:
            log(
                f"  mu {mu:g}: loss {res.fun:.4f}, power {p_mean:.3f} W, worst residual {worst:.2f} units "
                f"({res.nit} iterations, {res.message})"
            )
    return HopSolution(
        vx_cmd_m_s=tape.vx_cmd_m_s,
        z_m=tape.z0_m,
        n_ctrl=n,
        x=x,
        mean_power_w=p_mean,
        residual=out["residual"],
        penalty=out["penalty"],
        loss=float(res.fun),
        evaluations=count[0],
        runtime_s=time.perf_counter() - t0,
        history=history,
    )


def _open(tape: HopTape, x: np.ndarray, w: np.ndarray) -> bool:
    """Whether the hop at x is not periodic (some residual over one unit)."""
    tape.evaluate(to_params(x, tape.n_ctrl), w)
    return bool(np.max(np.abs(tape.readout()["residual"] / RESIDUAL_SCALES)) >= 1.0)


def adam(fun, x0: np.ndarray, box, steps: int, lr: float) -> np.ndarray:
    """``steps`` Adam steps on ``fun`` (returns loss, gradient), projected into the bounds ``box``; the best x seen."""
    lo, hi = np.array(box, np.float64).T
    x = np.array(x0, np.float64)
    m = np.zeros_like(x)
    v = np.zeros_like(x)
    best, best_x = math.inf, x.copy()
    for k in range(1, steps + 1):
        loss, g = fun(x)
        if loss < best:
            best, best_x = loss, x.copy()
        m = 0.9 * m + 0.1 * g
        v = 0.999 * v + 0.001 * g * g
        x = np.clip(x - lr * (m / (1 - 0.9**k)) / (np.sqrt(v / (1 - 0.999**k)) + 1e-12), lo, hi)
    return best_x


def gradient_check(tape: HopTape, x: np.ndarray, indices, mu: float = 3.0, step: float = 3.0e-3) -> list[dict]:
    """Tape gradient against central finite differences of the loss, one optimizer coordinate at a time."""
    n = tape.n_ctrl
    w = weights(mu)
    _, grad_p = tape.evaluate(to_params(x, n), w)
    grad = grad_p.copy()
    grad[2 * n :] *= STATE_SCALES
    rows = []
    for i in indices:
        xp, xm = x.copy(), x.copy()
        xp[i] += step
        xm[i] -= step
        fd = (tape.evaluate(to_params(xp, n), w)[0] - tape.evaluate(to_params(xm, n), w)[0]) / (2.0 * step)
        rows.append({"index": int(i), "name": parameter_name(i, n), "tape": float(grad[i]), "fd": float(fd)})
    return rows


def parameter_name(i: int, n_ctrl: int) -> str:
    if i < 2 * n_ctrl:
        return f"s_{'front' if i < n_ctrl else 'back'}[{i % n_ctrl}]"
    return ("pitch0", "pitch_rate0", "vx0", "omega_front0", "omega_back0")[i - 2 * n_ctrl]


assert len(RESIDUAL_SCALES) == N_RESIDUALS and len(STATE_SCALES) == N_STATE
