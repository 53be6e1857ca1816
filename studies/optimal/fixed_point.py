"""The periodic hop of MuJoCo itself near the optimized one, and a per-hop feedback around it.

The optimized hop is periodic in the differentiable model, not in ``HopperSim`` (SolverMuJoCo): its apex is not a
fixed point of MuJoCo's one-hop (Poincare) map. That map is also not smooth: the foot's impact depends on where in
MuJoCo's 1 ms step the foot reaches the ground (its phase, the fractional part of ``arrival_ms``), and the next apex
jumps by up to 15 residual units each time that phase wraps (docs/optimal_logs/closed_loop/map_jumps_1.5_0.4.log:
the apex 0.2 mm higher, the foot 0.1 ms later, across a millisecond). So the fixed point here fixes that phase too.

``find_fixed_point`` solves for the apex state (pitch, pitch rate, v_x; the height is the command's) and the inputs
``closed_loop.FP_INPUTS`` (on the optimal feed-forward, with the inner flight loops) such that one MuJoCo hop
returns to that apex at the commanded mean speed with the foot's arrival at the phase ``FixedPointConfig.phase``:
a Levenberg-Marquardt on the scaled residuals with forward-difference Jacobians (the phase's from the arrival time,
which is continuous), every difference and every damping one env of a batched ``ApexHopper`` (independent MuJoCo
worlds, about one's cost on the CPU). The rotor speeds at the apex are the previous iterate's end speeds (the
hop's tail is unpowered: they converge in one hop).

``fixed_point_model`` measures the map at the fixed point by central differences, the arrival time's derivatives
G = dt/ds and H = dt/dv with it, and the map again with the "descent" input moving each perturbed hop's arrival
back to the fixed point's phase (``phase_rule``): A = dy/ds and B = dy/dv under that rule. The per-hop feedback is
v = v* - K (s - s*) on the other five inputs, K the discrete-time LQR gain of (A, B) (Q: the inverse squared residual
scales; R: ``lqr_input_weight`` per squared input unit), then ``phase_rule`` for "descent": it moves the predicted
arrival to the nearest time of the fixed point's phase (never more than half a millisecond). ``closed_loop.closed_loop``
runs it (``StrideModel.gain``, ``StrideModel.arrival``).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace

import numpy as np

from hopnewton.tools.optimal.apex_hops import start_state
from hopnewton.tools.optimal.problem import HopSolution
from hopnewton.util.fields import check_numbers
from studies.optimal.closed_loop import (
    DESCENT,
    FP_INPUTS,
    OUTPUT_SCALES,
    STATE_NAMES,
    StrideGains,
    StrideModel,
    base_model,
    controlled_step,
    descent_input,
    hop_outputs,
    phase_rule,
)

FP_UNKNOWNS = ("pitch", "pitch_rate", "vx", *FP_INPUTS)
"""The fixed point's unknowns: the apex state's first three (in OUTPUT_SCALES units from the optimized apex) and
FP_INPUTS (in FP_STEPS units)."""
FP_RESIDUALS = ("pitch", "pitch_rate", "vx", "z", "vx_mean", "phase", "compression", "power")
"""Next apex - apex (z: - the command), mean speed - command, in OUTPUT_SCALES units; the touchdown's phase - the
target (wrapped to half a step) in ``phase_scale``; the leg's compression speed as it passes ``max_compression_m``
in ``compression_speed_scale``; the power over the floor in ``power_scale_w`` (the last two 0 where their scale is)."""
PERIODIC = 5
"""The first PERIODIC of FP_RESIDUALS are the periodicity residuals."""
FP_GAINS = StrideGains(pitch=1.0, pitch_rate=0.1, roll_lean=0.5, interpolate=True)
"""The inner loops of the fixed-point path: the pitch loop 6.7x and 5x stiffer than ``StrideGains``'s (at the headline
hop, the next apex then moves by under 1 unit for apex pitches within +-5 mrad away from the phase's jumps, where
with the default loop it moves by up to 4 units; 3.0 and 0.2 move the foot's arrival by 0.1 ms per mrad), and the
lateral foot placement (``StrideGains.roll_lean``: without it, the roll loop in flight alone, the roll grows 7-8x per
hop and tips the in-place hop over in its 11th-13th hop; with 0.5 rad per m/s it stays below 1e-4 rad over 20)."""
VZ_STEP = 0.002
"""Central-difference step of the start's v_z for the arrival's derivative (``StrideGains.apex_time``) [m/s]."""
MAP_STEPS = np.array([0.002, 0.02, 0.005, 0.0002])
"""Central-difference steps of the apex state (STATE_NAMES) for the map [rad, rad/s, m/s, m] (0.2 mm of height moves
the foot's arrival by about 0.1 ms)."""


@dataclass(frozen=True)
class FixedPointConfig:
    """The fixed-point solve and the feedback around it."""

    iterations: int = 12
    """Levenberg-Marquardt iterations at most."""
    tolerance: float = 0.1
    """Stop when every periodicity residual and the phase's are below this [units]."""
    phase: float = 0.75
    """The foot's arrival phase in MuJoCo's step at the fixed point (0-1; the headline hop's outputs vary least with
    it over 0.5-0.97, map_jumps_1.5_0.4.log, and jump at 0)."""
    phase_scale: float = 0.05
    """One residual unit of phase [steps]."""
    max_compression_m: float = 0.097
    """The compression mark of the compression residual [m] (the end-stop is at 0.1 m)."""
    compression_speed_scale: float = 0.0
    """One residual unit of compression speed at the mark [m/s]; 0: no such residual (the end-stop allowed)."""
    power_scale_w: float = 0.0
    """One residual unit of power above the floor [W]; 0: power not in the objective."""
    state_step: float = 0.1
    """Forward-difference step of the apex-state unknowns [OUTPUT_SCALES units]."""
    input_step: float = 0.5
    """Forward-difference step of the inputs, and the central-difference step of the map's [FP_STEPS units]."""
    lqr_input_weight: float = 1.0
    """R of the LQR, per squared input unit, against Q = 1 per squared residual unit of the apex state."""
    batch: int = 10
    """Envs of the batched hopper."""

    def __post_init__(self) -> None:
        check_numbers(self)
        if self.batch < 1 or min(self.state_step, self.input_step, self.phase_scale) <= 0.0 or self.phase >= 1.0:
            raise ValueError("FixedPointConfig: batch >= 1, positive steps and phase scale, phase in [0, 1)")


def evaluate_hops(
    hopper, solution: HopSolution, model: StrideModel, gains: StrideGains, points, omega0, leg_mark_m: float = math.inf
) -> list:
    """One MuJoCo hop per point (s (4,: STATE_NAMES), v (FP_INPUTS)), batched in ``hopper.n`` envs, each from the
    apex s with the rotor-pair speeds omega0 under ``closed_loop.controlled_step``. Per point: ``y``
    (STRIDE_OUTPUTS), ``power_w``, ``ok`` (ended at an apex, no fall), ``omega_pair`` at the end and
    ``ApexHopper.hop_batch``'s ``max_leg_q_m``, ``min_z_m``, ``leg_qd_at_mark``, ``arrival_ms``, ``duration_s``."""
    out = []
    for k in range(0, len(points), hopper.n):
        chunk = list(points[k : k + hopper.n])
        chunk += [chunk[0]] * (hopper.n - len(chunk))  # pad: the idle envs repeat the first point
        states = [start_state(np.asarray(s, np.float64)) for s, _ in chunk]
        hopper.reset(np.stack([q for q, _ in states]), np.stack([qd for _, qd in states]), omega0)
        steps = [controlled_step(solution, np.asarray(v, np.float64), model, gains, hopper) for _, v in chunk]
        for h in hopper.hop_batch(steps, 2 * solution.n_ctrl, leg_mark_m)[: min(hopper.n, len(points) - k)]:
            rec = {key: h[key] for key in ("max_leg_q_m", "min_z_m", "leg_qd_at_mark", "arrival_ms", "duration_s")}
            rec.update(
                y=hop_outputs(h["q"], h["qd"], h["duration_s"]),
                power_w=h["energy_j"] / h["duration_s"],
                ok=bool(h["apex"] and not h["fell"] and math.isfinite(h["arrival_ms"])),
                omega_pair=h["omega_pair"],
            )
            out.append(rec)
    return out


def wrap_phase(x: float) -> float:
    """A phase difference [steps] wrapped to [-0.5, 0.5)."""
    return (x + 0.5) % 1.0 - 0.5


def fp_residual(hop: dict, s0: np.ndarray, solution: HopSolution, cfg: FixedPointConfig) -> np.ndarray:
    """FP_RESIDUALS of one hop from the apex s0 (``evaluate_hops``'s record); 1e3 everywhere for a failed hop."""
    if not hop["ok"]:
        return np.full(len(FP_RESIDUALS), 1e3)
    target = np.concatenate([s0[:3], [solution.z_m, solution.vx_cmd_m_s]])
    periodic = (hop["y"] - target) / OUTPUT_SCALES
    phase = wrap_phase(hop["arrival_ms"] - cfg.phase) / cfg.phase_scale
    stop = hop["leg_qd_at_mark"] / cfg.compression_speed_scale if cfg.compression_speed_scale > 0.0 else 0.0
    power = (hop["power_w"] - solution.mean_power_w) / cfg.power_scale_w if cfg.power_scale_w > 0.0 else 0.0
    return np.concatenate([periodic, [phase, stop, power]])


def _point(p: np.ndarray, s_opt: np.ndarray, z_m: float) -> tuple[np.ndarray, np.ndarray]:
    """The apex state and inputs of the unknowns p (FP_UNKNOWNS)."""
    s = np.concatenate([s_opt[:3] + p[:3] * OUTPUT_SCALES[:3], [z_m]])
    return s, p[3:]


def find_fixed_point(
    solution: HopSolution,
    gains: StrideGains | None = None,
    cfg: FixedPointConfig | None = None,
    hopper=None,
    log=None,
    start: np.ndarray | None = None,
) -> tuple[StrideModel, list[dict]]:
    """The MuJoCo fixed point near the optimized hop (module docstring). Returns the ``StrideModel`` of the optimized
    hop's phases and reference with s_star, v_star, omega0 and y0 of the fixed point (A, B, gain not yet measured),
    and the iterations' history. ``start``: the first iterate (FP_UNKNOWNS; default 0, the optimized hop)."""
    from hopnewton.tools.optimal.apex_hops import ApexHopper
    from hopnewton.tools.optimal.replay import apex_state

    gains = replace(gains or FP_GAINS, interpolate=True)
    cfg = cfg or FixedPointConfig()
    hopper = hopper or ApexHopper(num_envs=cfg.batch)
    model = base_model(solution, gains, hopper)
    s_opt, omega0 = model.s_star.copy(), apex_state(solution)[2]
    n = len(FP_UNKNOWNS)
    steps = np.array([cfg.state_step] * 3 + [cfg.input_step] * (n - 3))
    p = np.zeros(n) if start is None else np.asarray(start, np.float64).copy()
    history, iphase = [], FP_RESIDUALS.index("phase")
    for it in range(cfg.iterations + 1):
        points = [_point(p + steps[k] * np.eye(n)[k], s_opt, solution.z_m) for k in range(n)]
        points.insert(0, _point(p, s_opt, solution.z_m))
        hops = evaluate_hops(hopper, solution, model, gains, points, omega0, cfg.max_compression_m)
        r = np.array([fp_residual(h, s, solution, cfg) for h, (s, _) in zip(hops, points, strict=True)])
        r0, jac = r[0], (r[1:] - r[0]).T / steps
        t = np.array([h["arrival_ms"] for h in hops])
        jac[iphase] = (t[1:] - t[0]) / steps / cfg.phase_scale  # the arrival time is continuous, its phase wraps
        history.append(_record(it, p, r0, hops[0], omega0))
        if log is not None:
            log(
                f"  fixed point {it}: worst {np.max(np.abs(r0[: PERIODIC + 1])):.3f} units, residuals "
                f"{np.round(r0, 3).tolist()}, {hops[0]['power_w']:.4f} W, compression "
                f"{1000 * hops[0]['max_leg_q_m']:.2f} mm, arrival {hops[0]['arrival_ms']:.3f} ms, unknowns "
                f"{np.round(p, 3).tolist()}"
            )
        omega0 = hops[0]["omega_pair"]  # the tail is unpowered: the rotor speeds converge in one hop
        if np.max(np.abs(r0[: PERIODIC + 1])) < cfg.tolerance or it == cfg.iterations:
            break
        h_d = jac[iphase, 3 + DESCENT] * cfg.phase_scale  # [ms per input unit]
        if abs(r0[iphase]) * cfg.phase_scale > 0.2 and h_d > 0.0:  # far from the phase: move it alone
            p = p.copy()
            p[3 + DESCENT] = descent_input(p[3 + DESCENT], -r0[iphase] * cfg.phase_scale, h_d)
            continue
        p = _lm_step(hopper, solution, model, gains, p, r0, jac, s_opt, omega0, cfg)
        if p is None:
            if log is not None:
                log("  fixed point: no damping lowers the residual; stopped")
            break
    best = history[-1]
    p = np.asarray(best["unknowns"])
    s_star, v_star = _point(p, s_opt, solution.z_m)
    model.s_star, model.v_star, model.omega0 = s_star, v_star, np.asarray(best["omega_pair_start"])
    model.y_star = np.concatenate([s_star, [solution.vx_cmd_m_s]])
    model.y0 = np.asarray(best["y"])
    return model, history


def _record(it: int, p: np.ndarray, r0: np.ndarray, hop: dict, omega0: np.ndarray) -> dict:
    return {
        "iteration": it,
        "unknowns": p.tolist(),
        "residual": dict(zip(FP_RESIDUALS, r0.tolist(), strict=True)),
        "worst_periodic_units": float(np.max(np.abs(r0[:PERIODIC]))),
        "power_w": hop["power_w"],
        "max_leg_q_m": hop["max_leg_q_m"],
        "min_z_m": hop["min_z_m"],
        "arrival_ms": hop["arrival_ms"],
        "y": hop["y"].tolist(),
        "omega_pair_start": np.asarray(omega0).tolist(),
    }


def _lm_step(hopper, solution, model, gains, p, r0, jac, s_opt, omega0, cfg) -> np.ndarray | None:
    """The Levenberg-Marquardt step of the least residual among hopper.n dampings (1e-4 to 1e2 times the mean
    squared column norm of the Jacobian), each one env; None if none lowers the sum of squares."""
    jtj, jtr = jac.T @ jac, jac.T @ r0
    scale = max(float(np.mean(np.diag(jtj))), 1e-12)
    trials = [p - np.linalg.solve(jtj + lam * np.eye(len(p)), jtr) for lam in scale * np.logspace(-4, 2, hopper.n)]
    points = [_point(t, s_opt, solution.z_m) for t in trials]
    hops = evaluate_hops(hopper, solution, model, gains, points, omega0, cfg.max_compression_m)
    costs = [float(np.sum(fp_residual(h, s, solution, cfg) ** 2)) for h, (s, _) in zip(hops, points, strict=True)]
    best = int(np.argmin(costs))
    return trials[best] if costs[best] < float(np.sum(r0**2)) else None


def fixed_point_model(
    solution: HopSolution,
    gains: StrideGains | None = None,
    cfg: FixedPointConfig | None = None,
    device: str = "cpu",
    log=None,
    start: np.ndarray | None = None,
) -> tuple[StrideModel, dict]:
    """The fixed point (``find_fixed_point``), the one-hop map there (module docstring: 2 x 2 x (4 + 6) hops) and
    the LQR gain: the ``StrideModel`` that ``closed_loop.closed_loop`` runs (with ``StrideGains(interpolate=True)``)
    and a report (the history, the maps, the eigenvalues of A on the apex state, open loop and under the gain)."""
    from scipy.linalg import solve_discrete_are

    from hopnewton.tools.optimal.apex_hops import ApexHopper

    gains = replace(gains or FP_GAINS, interpolate=True)
    cfg = cfg or FixedPointConfig()
    hopper = ApexHopper(device, num_envs=cfg.batch)
    model, history = find_fixed_point(solution, gains, cfg, hopper, log, start)
    ns, ni = len(STATE_NAMES), len(FP_INPUTS)
    deltas = [np.concatenate([MAP_STEPS * e, np.zeros(ni)]) for e in np.eye(ns)]
    deltas += [np.concatenate([np.zeros(ns), cfg.input_step * e]) for e in np.eye(ni)]
    steps = np.concatenate([MAP_STEPS, np.full(ni, cfg.input_step)])

    def central(deltas_pm) -> tuple[np.ndarray, np.ndarray, bool]:
        pts = [(model.s_star + d[:ns], model.v_star + d[ns:]) for d in deltas_pm]
        hops = evaluate_hops(hopper, solution, model, gains, pts, model.omega0, cfg.max_compression_m)
        y, t = np.array([h["y"] for h in hops]), np.array([h["arrival_ms"] for h in hops])
        half = len(deltas)
        return (y[:half] - y[half:]).T / (2 * steps), (t[:half] - t[half:]) / (2 * steps), all(h["ok"] for h in hops)

    raw, dt, ok_raw = central(deltas + [-d for d in deltas])
    arrival = {
        "t_ms": history[-1]["arrival_ms"],
        "ds": dt[:ns].tolist(),
        "dv": dt[ns:].tolist(),
        "v_star": float(model.v_star[DESCENT]),
    }
    if gains.apex_time:  # the hop's start 0-1 ms past the apex moves the arrival: dt/dv_z [ms per m/s]
        pts = [(np.r_[model.s_star, d], model.v_star) for d in (VZ_STEP, -VZ_STEP)]
        t_vz = [h["arrival_ms"] for h in evaluate_hops(hopper, solution, model, gains, pts, model.omega0)]
        arrival["vz"] = (t_vz[0] - t_vz[1]) / (2 * VZ_STEP)
    held = [np.concatenate([d[:ns], phase_rule(arrival, d[:ns], d[ns:])]) for d in deltas]
    held_m = [np.concatenate([-d[:ns], phase_rule(arrival, -d[:ns], -d[ns:])]) for d in deltas]
    phase_map, _, ok_held = central(held + held_m)
    model.a, model.b, model.arrival = phase_map[:, :ns], phase_map[:, ns:], arrival
    # the LQR on the apex state in residual units, x = (s - s*) / scale, on the inputs but "descent"
    scale = OUTPUT_SCALES[:ns]
    a_u = model.a[:ns] * scale[None, :] / scale[:, None]
    use = [k for k in range(ni) if k != DESCENT]
    b_u = model.b[:ns, use] / scale[:, None]
    r = cfg.lqr_input_weight * np.eye(len(use))
    p = solve_discrete_are(a_u, b_u, np.eye(ns), r)
    k_u = np.linalg.solve(r + b_u.T @ p @ b_u, b_u.T @ p @ a_u)
    model.gain = np.zeros((ni, ns))
    model.gain[use] = k_u / scale[None, :]
    a_raw = raw[:ns, :ns] * scale[None, :] / scale[:, None]
    report = {
        "fixed_point": history[-1],
        "history": history,
        "map_ok": ok_raw and ok_held,
        "arrival": arrival,
        "eigenvalues_raw": _pairs(np.linalg.eigvals(a_raw)),
        "eigenvalues_open_loop": _pairs(np.linalg.eigvals(a_u)),
        "eigenvalues_lqr": _pairs(np.linalg.eigvals(a_u - b_u @ k_u)),
        "a_raw_units": a_raw.tolist(),
        "a_units": a_u.tolist(),
        "b_units": b_u.tolist(),
        "gain_units": k_u.tolist(),
        "config": asdict(cfg),
    }
    if log is not None:
        log(
            f"  map at the fixed point: |eig A| {np.round(np.abs(np.linalg.eigvals(a_raw)), 3).tolist()} (descent "
            f"input fixed), {np.round(np.abs(np.linalg.eigvals(a_u)), 3).tolist()} (phase rule), "
            f"{np.round(np.abs(np.linalg.eigvals(a_u - b_u @ k_u)), 3).tolist()} (phase rule and LQR)"
        )
    return model, report


def _pairs(values: np.ndarray) -> list[list[float]]:
    return [[float(e.real), float(e.imag)] for e in values]
