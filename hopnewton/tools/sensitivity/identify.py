"""Gradient-based identification of (kd, m_b) from noisy body and foot heights, with its Cramer-Rao bound."""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field

import numpy as np
import warp as wp

from hopnewton.tools.sensitivity.contact import _check_positive, restitution_from_kd
from hopnewton.tools.sensitivity.touchdown import TouchdownSim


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
