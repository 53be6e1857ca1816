"""The periodic-hop trajectory optimization: decision vector, initial guess, bounds, penalty weights, L-BFGS-B with
a penalty continuation on the tape gradient, and the gradient check against finite differences."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from hopnewton import G
from hopnewton.tools.optimal.kernels import N_RESIDUALS, N_STATE, RESIDUAL_NAMES
from hopnewton.tools.optimal.tape import CONTROL_MS, MOTOR_DT_S, HopTape, TapeConfig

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
    restore_steps: int = 12
    """Where the last penalty stage ends short of a periodic hop: up to this many Levenberg-Marquardt (Gauss-Newton)
    steps on the scaled residuals alone, from the tape's residual Jacobian (``restore_periodic``), until every
    residual is below ``restore_target`` units (0: no restoration, the behaviour of the grids before it). The
    penalty loss cannot get there at mu = 300: L-BFGS-B on mu ||r||^2 stops with "RELATIVE REDUCTION OF F" at
    1-1.5 units (the float32 loss's round-off against an ill-conditioned sum of 10 squares in 100+ variables)."""
    restore_target: float = 0.5
    """Worst scaled residual [units] at which the restoration stops (periodic means below 1)."""
    tape: TapeConfig = field(default_factory=TapeConfig)


def passive_period_s(z_m: float, asset=None) -> float:
    """A hop period to start from [s]: two ballistic falls from the apex to the touchdown height, plus the stance
    of the body on the leg spring at that touchdown speed (``hopnewton.physics.analytic.spring_mass_stance``).

    The touchdown height is the body's with the foot on the ground and the leg at rest (0.13 m); the forward speed
    does not enter.
    """
    from hopnewton import DEFAULT_ASSET
    from hopnewton.physics.analytic import spring_mass_stance
    from hopnewton.physics.asset import read_asset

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
    loss = float(res.fun)
    if cfg.restore_steps > 0 and worst >= 1.0:
        x, evals, note = restore_periodic(tape, x, cfg.restore_steps, cfg.restore_target)
        count[0] += evals
        loss, _ = tape.evaluate(to_params(x, n), w)
        out = tape.readout()
        p_mean = out["energy_j"] / tape.period_s
        worst = float(np.max(np.abs(out["residual"] / RESIDUAL_SCALES)))
        history.append({"mu": "restore", "loss": loss, "mean_power_w": p_mean, "max_scaled_residual": worst})
        if log is not None:
            log(f"  restore: power {p_mean:.3f} W, worst residual {worst:.2f} units ({evals} evaluations, {note})")
    return HopSolution(
        vx_cmd_m_s=tape.vx_cmd_m_s,
        z_m=tape.z0_m,
        n_ctrl=n,
        x=x,
        mean_power_w=p_mean,
        residual=out["residual"],
        penalty=out["penalty"],
        loss=float(loss),
        evaluations=count[0],
        runtime_s=time.perf_counter() - t0,
        history=history,
    )


def residual_jacobian(tape: HopTape, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """The scaled residuals r / RESIDUAL_SCALES at x, their Jacobian in optimizer units (N_RESIDUALS, len(x)) and the
    tilt path penalty, from N_RESIDUALS + 1 tape gradients.

    The tape differentiates only its loss, E / T + sum_k w_k r_k^2 + w_tilt penalty; with w = 0 that is d(E/T)/dp,
    and with only w_k = F / (2 scale_k r_k) the adjoint of r_k is F / scale_k exactly, so the gradient less the first
    one, over F, is row k of the Jacobian of the scaled residuals (F = 100 keeps it well above the power's gradient).
    """
    n = tape.n_ctrl
    p = to_params(x, n)
    zero = np.zeros(N_RESIDUALS + 1)
    _, g0 = tape.evaluate(p, zero)
    r = tape.residual.numpy().astype(np.float64)
    pen = float(tape.penalty.numpy()[0])
    jac = np.empty((N_RESIDUALS, len(x)))
    f = 100.0
    for k in range(N_RESIDUALS):
        w = zero.copy()
        rk = r[k] if abs(r[k]) > 1e-20 else 1e-20
        w[k] = f / (2.0 * RESIDUAL_SCALES[k] * rk)
        _, g = tape.evaluate(p, w)
        jac[k] = (g - g0) / f
    jac[:, 2 * n :] *= STATE_SCALES
    return r / RESIDUAL_SCALES, jac, pen


RESTORE_DAMPING = (1.0e-6, 1.0e-5, 1.0e-4, 1.0e-3, 1.0e-2, 1.0e-1, 1.0, 10.0)
"""Levenberg-Marquardt damping tried at each restoration step, relative to the mean squared column norm of J."""


def restore_periodic(tape: HopTape, x: np.ndarray, steps: int, target: float = 0.5) -> tuple[np.ndarray, int, str]:
    """Levenberg-Marquardt on the scaled residuals (and the tilt penalty, which must not grow) within the bounds:
    each step solves min ||J d + r||^2 + lam ||d||^2 over the box (``scipy.optimize.lsq_linear``) and is taken only
    where sum r^2 + TILT_WEIGHT penalty falls (else lam x 10). The power is left to the penalty stages before it; the
    step is the least change that closes the hop. Returns (x, tape evaluations, why it stopped)."""
    from scipy.optimize import lsq_linear

    lo, hi = np.array(bounds(tape.n_ctrl), np.float64).T
    x = np.array(x, np.float64)
    evals = 0
    for step in range(steps + 1):
        r, jac, pen = residual_jacobian(tape, x)
        evals += N_RESIDUALS + 1
        merit = float(r @ r + TILT_WEIGHT * pen)
        if np.max(np.abs(r)) < target:
            return x, evals, f"worst residual below {target:g} units after {step} steps"
        if step == steps:
            return x, evals, f"{steps} steps"
        if not np.all(np.isfinite(jac)):
            return x, evals, "non-finite Jacobian"
        scale = float(np.mean(np.sum(jac * jac, axis=0))) + 1e-12
        best = (merit, None)
        for lam_rel in RESTORE_DAMPING:  # a sweep, not a schedule: the residual is kinked at the 1e-3 scale
            a = np.vstack([jac, math.sqrt(lam_rel * scale) * np.eye(len(x))])
            b = np.concatenate([-r, np.zeros(len(x))])
            d = lsq_linear(a, b, bounds=(lo - x, hi - x), method="bvls").x
            x_new = np.clip(x + d, lo, hi)
            tape.evaluate(to_params(x_new, tape.n_ctrl), np.zeros(N_RESIDUALS + 1))
            evals += 1
            r_new = tape.residual.numpy().astype(np.float64) / RESIDUAL_SCALES
            m_new = float(r_new @ r_new + TILT_WEIGHT * float(tape.penalty.numpy()[0]))
            if np.all(np.isfinite(r_new)) and m_new < best[0]:
                best = (m_new, x_new)
        if best[1] is None:
            return x, evals, f"no step reduces the residual after {step} steps"
        x = best[1]
    raise AssertionError("unreachable")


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
