"""Hop-to-hop control that plans each hop in MuJoCo itself: a check of whether MuJoCo's one-hop map can be held at
all, where a linear model of it cannot.

Around the headline hop's MuJoCo fixed point (``fixed_point.py``) the one-hop map has an eigenvalue of about 16 per
hop and jumps by 1-15 units where the foot's arrival crosses fine features of MuJoCo's 1 ms step, so a per-hop LQR
on a linear model of it (``closed_loop.closed_loop`` with ``fixed_point_model``'s gain) needs that model to predict
the next apex to a few percent over the errors it meets, and it does not (docs/OPTIMAL.md). Here each hop's inputs are
solved for instead: from the measured state at the apex (all of it: body, leg, rotor speeds, copied into every env
of a batched ``ApexHopper``), a few Levenberg-Marquardt steps on the inputs ``SHOT_INPUTS`` (forward-difference
Jacobians, every difference and every damping one env) bring that hop's next apex and mean speed to the fixed
point's, with the descent input set by the touchdown-phase rule (``fixed_point.phase_rule``) for each candidate; the
best candidate then runs in the main hopper. The planner knows MuJoCo exactly (its model is the simulator), so this
says whether inputs exist that keep the hop periodic hop after hop, and at what power; it is not a controller that
a robot could run.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from hopnewton.tools.optimal.apex_hops import start_state
from hopnewton.tools.optimal.problem import HopSolution
from studies.optimal.closed_loop import (
    DESCENT,
    FP_INPUTS,
    OUTPUT_SCALES,
    StrideGains,
    StrideModel,
    boundary_state,
    closed_loop,
    closed_loop_summary,
    controlled_step,
    hop_outputs,
    hop_record,
    hop_traces,
    stride_inputs,
)

SHOT_INPUTS = tuple(k for k in range(len(FP_INPUTS)) if k != DESCENT)
"""Indices into FP_INPUTS of the inputs solved for per hop (all but the descent, which the phase rule sets)."""


@dataclass(frozen=True)
class ShootingConfig:
    """The per-hop solve."""

    iterations: int = 3
    """Levenberg-Marquardt steps per hop at most (each: a forward-difference Jacobian at the best inputs so far, one
    batch, then one batch of dampings)."""
    tolerance: float = 0.2
    """Stop a hop's solve when every predicted residual (next apex - the fixed point's, mean speed - the command) is
    below this [units]."""
    step: float = 0.2
    """Forward-difference step of the inputs [FP_STEPS units]."""
    batch: int = 12
    """Envs of the planning hopper (one base, len(SHOT_INPUTS) differences, the rest dampings)."""


def _units(q: np.ndarray, qd: np.ndarray, duration_s: float, model: StrideModel) -> np.ndarray:
    """A hop's outputs (``hop_outputs``, from its end state q, qd) minus the fixed point's, in OUTPUT_SCALES units."""
    return (hop_outputs(q, qd, duration_s) - model.y_star) / OUTPUT_SCALES


def _candidates(model: StrideModel, s: np.ndarray, inputs: list[np.ndarray]) -> list[np.ndarray]:
    """The inputs with the descent input set by the phase rule for the apex state s (STATE_NAMES and v_z)."""
    from studies.optimal.closed_loop import phase_rule

    ds = s[:4] - model.s_star
    return [model.v_star + phase_rule(model.arrival, ds, v - model.v_star, float(s[4])) for v in inputs]


def plan_hop(
    planner, solution: HopSolution, model: StrideModel, gains: StrideGains, state, v0: np.ndarray, cfg: ShootingConfig
) -> tuple[np.ndarray, dict]:
    """The inputs for the next hop from the full state (joint_q, joint_qd, per-rotor speeds [rad/s]) of the main
    hopper: LM from v0 on SHOT_INPUTS, every candidate one env of ``planner`` started from that state. Returns the
    best inputs found and a record (its predicted residuals [units], the Jacobians measured, the hops evaluated)."""
    q, qd, omega = state
    q = np.array(q, np.float64)
    q[:2] = 0.0  # the hop's outputs are from x = 0 (its mean speed)
    s = boundary_state(q, qd)
    n, k = planner.n, len(SHOT_INPUTS)

    def run(inputs: list[np.ndarray]) -> tuple[list[np.ndarray], np.ndarray]:
        vs = _candidates(model, s, inputs)
        pad = vs + [vs[0]] * (n - len(vs))
        planner.reset(q, qd, np.zeros(2))
        planner.omega.assign(np.broadcast_to(np.asarray(omega, np.float32), (n, 4)).copy())
        hops = planner.hop_batch(
            [controlled_step(solution, v, model, gains, planner) for v in pad], 2 * solution.n_ctrl
        )
        r = np.array(
            [
                _units(h["q"], h["qd"], h["duration_s"], model)
                if h["apex"] and not h["fell"]
                else np.full(len(OUTPUT_SCALES), 1e3)
                for h in hops[: len(vs)]
            ]
        )
        return vs, r

    v = np.asarray(v0, np.float64).copy()
    best_v, best_r, evaluated, jacobians = v, None, 0, 0
    for _ in range(cfg.iterations):
        vs, r = run([v] + [v + cfg.step * np.eye(len(v))[j] for j in SHOT_INPUTS])
        evaluated, jacobians = evaluated + len(vs), jacobians + 1
        if best_r is None or np.sum(r[0] ** 2) < np.sum(best_r**2):
            best_v, best_r = vs[0], r[0]
        if np.max(np.abs(best_r)) < cfg.tolerance:
            break
        jac = (r[1:] - r[0]).T / cfg.step  # (outputs, SHOT_INPUTS)
        jtj, jtr = jac.T @ jac, jac.T @ r[0]
        scale = max(float(np.mean(np.diag(jtj))), 1e-12)
        steps = []
        for lam in scale * np.logspace(-4, 1, n):
            dv = np.zeros(len(v))
            dv[list(SHOT_INPUTS)] = -np.linalg.solve(jtj + lam * np.eye(k), jtr)
            steps.append(v + dv)
        vs, r = run(steps)
        evaluated += len(vs)
        j = int(np.argmin(np.sum(r**2, axis=1)))
        if np.sum(r[j] ** 2) < np.sum(best_r**2):
            best_v, best_r = vs[j], r[j]
        if np.max(np.abs(best_r)) < cfg.tolerance:
            break
        v = best_v
    return best_v, {"predicted_units": best_r.tolist(), "jacobians": jacobians, "hops_evaluated": evaluated}


def shooting_closed_loop(
    solution: HopSolution,
    hops: int,
    model: StrideModel,
    gains: StrideGains,
    cfg: ShootingConfig | None = None,
    device: str = "cpu",
    log=None,
) -> dict:
    """``hops`` hops in MuJoCo from the fixed point's apex (``model``: ``fixed_point.fixed_point_model``'s), each
    with the inputs ``plan_hop`` finds from its start (from the LQR's and the phase rule's, ``stride_inputs``). The
    output of ``closed_loop.closed_loop``: the traces of all hops (``hop_traces``) and ``summary``
    (``closed_loop_summary``), each hop with its plan."""
    from hopnewton.tools.optimal.apex_hops import ApexHopper

    cfg = cfg or ShootingConfig()
    hopper, planner = ApexHopper(device), ApexHopper(device, num_envs=cfg.batch)
    hopper.reset(*start_state(model.s_star), model.omega0)
    per_hop, traces = [], []
    for n in range(hops):
        start = hopper.state()
        omega = hopper.omega.numpy()[0].copy()
        v0 = stride_inputs(model, boundary_state(*start[:2])[:5], gains)
        v, plan = plan_hop(planner, solution, model, gains, (start[0], start[1], omega), v0, cfg)
        hop = hopper.hop(controlled_step(solution, v, model, gains, hopper), 2 * solution.n_ctrl)
        end = hopper.state()
        traces.append(hop)
        q_end = end[0].copy()
        q_end[0] -= start[0][0]
        achieved = _units(q_end, end[1], hop["duration_s"], model)
        per_hop.append({**hop_record(hop, start, end, v, solution), "plan": plan, "achieved_units": achieved.tolist()})
        if log is not None:
            h = per_hop[-1]
            log(
                f"  hop {n + 1}: worst {h['max_scaled_residual']:.2f} units, {h['mean_power_w']:.4f} W, planned "
                f"{np.round(plan['predicted_units'], 2).tolist()}, achieved {np.round(achieved, 2).tolist()} "
                f"({plan['jacobians']} Jacobians, {plan['hops_evaluated']} hops), inputs {np.round(v, 2).tolist()}"
            )
        if per_hop[-1]["fell"]:
            break
    return {**hop_traces(traces), "summary": closed_loop_summary(per_hop, solution, gains, model, hops)}


@dataclass(frozen=True)
class FixedPointRun:
    """How ``python -m studies.optimal.hold --fixed-point`` finds MuJoCo's fixed point and holds the hop around it. The
    defaults are the plain --fixed-point path's (FP_GAINS, ``FixedPointConfig()``, the LQR); ``HEADLINE_RUN`` is what
    the headline hop (1.5 m/s, 0.4 m) needs to repeat for 20 hops (docs/OPTIMAL.md)."""

    descent: float = 0.0
    """The descent input's start in the fixed-point solve [FP_STEPS units] (the other unknowns start at 0)."""
    phase: float | None = None
    """``FixedPointConfig.phase``, the foot's arrival phase at the fixed point (None: its default)."""
    apex_time: bool = False
    """``StrideGains.apex_time`` (the feed-forward before the touchdown indexed by the time since the apex, and the
    start's v_z in the phase rule), in the solve and the hops."""
    roll: tuple[float, float, float] | None = None
    """The roll loop of the hops (``StrideGains`` roll, roll_rate, roll_lean; the fixed point is solved with
    FP_GAINS'); None: FP_GAINS'."""
    plan: bool = False
    """Each hop's inputs solved in MuJoCo itself (``shooting_closed_loop``) instead of the LQR's."""

    def __post_init__(self) -> None:
        if not abs(self.descent) <= 20.0:  # NaN too
            raise ValueError(f"the descent start must be finite and within 20 units, got {self.descent:g}")
        if self.phase is not None and not 0.0 <= self.phase < 1.0:
            raise ValueError(f"the arrival phase must be in [0, 1), got {self.phase:g}")
        if self.roll is not None and (len(self.roll) != 3 or not all(np.isfinite(self.roll))):
            raise ValueError(f"the roll loop takes 3 finite gains (roll, roll rate, roll lean), got {self.roll}")


HEADLINE_RUN = FixedPointRun(descent=1.0, phase=0.87, apex_time=True, roll=(0.15, 0.02, 0.3), plan=True)
"""The headline hop held for 20 of 20 hops at 1.0611 W, +3.2 % over the floor (docs/optimal_logs/closed_loop:
drivers/fixed_point.py's ``... 1.0 0.1 1 0.87 apex`` and drivers/shooting.py's ``... 0.15 0.02 0.3``)."""


def fixed_point_closed_loop(
    solution: HopSolution, hops: int, run: FixedPointRun | None = None, device: str = "cpu", log=None
) -> dict:
    """MuJoCo's fixed point near the optimized hop and the map there (``fixed_point.fixed_point_model``, as ``run``
    says), then ``hops`` hops around it under the LQR (``closed_loop.closed_loop``) or, with ``run.plan``, planned
    (``shooting_closed_loop``): the traces of all hops and ``summary`` (the fixed point's report in its
    ``fixed_point``)."""
    from studies.optimal.fixed_point import FP_GAINS, FP_UNKNOWNS, FixedPointConfig, fixed_point_model

    run = run or FixedPointRun()
    gains = replace(FP_GAINS, apex_time=True) if run.apex_time else FP_GAINS
    cfg = FixedPointConfig() if run.phase is None else FixedPointConfig(phase=run.phase)
    start = None
    if run.descent != 0.0:
        start = np.zeros(len(FP_UNKNOWNS))
        start[FP_UNKNOWNS.index("descent")] = run.descent
    model, report = fixed_point_model(solution, gains, cfg, device, log, start)
    if run.roll is not None:
        gains = replace(gains, roll=run.roll[0], roll_rate=run.roll[1], roll_lean=run.roll[2])
    if run.plan:
        out = shooting_closed_loop(solution, hops, model, gains, device=device, log=log)
    else:
        out = closed_loop(solution, hops, gains, device, model)
    out["summary"]["fixed_point"] = report
    return out
