"""The optimized hop in the main simulator under feedback: ``HopperSim`` (SolverMuJoCo), the optimal throttles as
feed-forward, and a hop-to-hop (stride) controller around the optimal hop, its extra power counted.

The open-loop replay (``replay.py``) drifts off the periodic hop within one or two hops: the body is pitch-unstable
and the two contact models differ (docs/OPTIMAL.md). A tracking of the differentiable hop's trajectory indexed by
time does not hold it either (pitch feedback in stance turns pitch error into forward speed: there the ground sets the
pitch, and more thrust on the pitched body pushes it forwards), so the feedback here is a hopper's: an inner pitch
loop in flight and a correction once per hop. The hops run from apex to apex (``apex_hops.ApexHopper``: a hop ends at
the first millisecond after its stance with v_z <= 0, and the next hop's control steps, and the feed-forward, start
there). At each apex the controller reads s_k = (pitch, pitch rate, v_x, z) and chooses STRIDE_INPUTS for the next
hop (``stride_throttle``): a scale on the stance pulse, a front/back differential in stance, and offsets of the inner
loop's pitch reference in the descending flight (the touchdown lean: foot placement) and in the ascending flight.

Their effect is measured in MuJoCo itself (``fit_stride_model``): one hop from the optimized apex state with the
feed-forward alone gives y_0 (the hop's outputs STRIDE_OUTPUTS: the next apex's s and the hop's mean speed) and the
inner loop's reference (that hop's pitch and pitch rate at each control step); one hop per perturbed state component
and per input gives A = dy/ds and B = dy/dv by forward differences. Each hop then takes the v that minimizes
|| (y_0 + A (s_k - s*) + B v - y*) / scale ||^2 + damping || v ||^2 within +-max_input (``scipy.optimize.lsq_linear``;
y* the optimized apex state and the commanded speed, scale the residual scales of docs/OPTIMAL.md), v in units of
the difference steps STRIDE_STEPS.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np

from hopnewton import G
from hopnewton.physics.rotations import euler_zyx
from hopnewton.tools.optimal.apex_hops import start_state
from hopnewton.tools.optimal.kernels import RESIDUAL_NAMES
from hopnewton.tools.optimal.problem import RESIDUAL_SCALES, HopSolution, throttles
from hopnewton.tools.optimal.tape import CONTROL_MS, MOTOR_DT_S
from hopnewton.util.fields import check_numbers

STATE_NAMES = ("pitch", "pitch_rate", "vx", "z")
"""The apex state the stride controller reads [rad, rad/s, m/s, m] (v_z is 0 there, to 0.01 m/s)."""
STATE_STEPS = np.array([-0.002, -0.02, -0.005, -0.0005])
"""Forward-difference steps of the apex state, in its units: below the optimized apex, where the headline hop's
one-hop map is smooth (above it the leg strikes its end-stop harder in MuJoCo and the map jumps, docs/OPTIMAL.md)."""
STRIDE_OUTPUTS = (*STATE_NAMES, "vx_mean")
OUTPUT_SCALES = RESIDUAL_SCALES[[RESIDUAL_NAMES.index(k) for k in STRIDE_OUTPUTS]]
STRIDE_INPUTS = ("pulse", "stance_diff", "lean", "ascent_pitch")
STRIDE_STEPS = np.array([0.05, 0.005, 0.01, 0.01])
"""One unit of each input: the stance pulse (touchdown to the end of the ascent window) x (1 + 0.05 v); 0.005 throttle
of front-minus-back differential in stance; 0.01 rad added to the pitch reference of the descending flight (the
touchdown lean: foot placement) and of the ascending flight."""
FP_INPUTS = (*STRIDE_INPUTS, "brake", "descent")
"""The inputs of the MuJoCo fixed point (``fixed_point``): STRIDE_INPUTS and two more, each added to both pairs'
throttles: "brake", over BRAKE_WINDOW around the touchdown (thrust against the compression: the headline hop's leg
strikes its end-stop at about 0.9 m/s in MuJoCo), and "descent", over the descending flight before that window (it
moves the touchdown's time: ``fixed_point``'s touchdown-phase rule)."""
BRAKE, DESCENT = FP_INPUTS.index("brake"), FP_INPUTS.index("descent")
FP_STEPS = np.array([*STRIDE_STEPS, 0.02, 0.01])
"""One unit of each of FP_INPUTS: STRIDE_STEPS, then 0.02 and 0.01 throttle."""
BRAKE_WINDOW = (-2, 4)
"""Control steps of the brake around the optimized hop's touchdown step (the rotor lag is 2.3 steps)."""


DESCENT_SLACK = 0.05
"""A descent input this far below zero is taken as zero by ``phase_rule`` (the arrival then off by at most
0.05 ms) rather than moved a millisecond later."""


@dataclass(frozen=True)
class StrideGains:
    """How the stride controller trades the residuals against the size of its inputs."""

    damping: float = 0.01
    """Weight on || v ||^2 (v in STRIDE_STEPS units) against the squared scaled residuals."""
    max_input: float = 20.0
    """Bound on |v| of every input, in STRIDE_STEPS units."""
    feedback: float = 1.0
    """Factor on the state feedback A (s_k - s*) (0: the trim for the mismatch y_0 - y* alone)."""
    pitch: float = 0.15
    """Inner loop, in flight: front-minus-back throttle per rad of pitch error against the feed-forward hop's."""
    pitch_rate: float = 0.02
    """Inner loop: per rad/s of pitch-rate error."""
    roll: float = 0.15
    """Roll loop, in flight: left-minus-right throttle per rad of roll (the body's inertia about x is its inertia
    about y, so the pitch loop's gain)."""
    roll_rate: float = 0.02
    """Roll loop: per rad/s of roll rate."""
    roll_lean: float = 0.0
    """Roll reference in the descending flight per m/s of lateral speed v_y (the lateral foot placement: a body rolled
    positive puts its foot at +y; 0: the reference is 0 throughout)."""
    apex_margin_m: float = 0.0
    """Aim the apexes this much below the optimized one (whose stance comes within a few mm of the leg's end-stop in
    MuJoCo, where the one-hop map jumps)."""
    tail_steps: int = 8
    """Control steps before the hop boundary without any input (the rotor speed at the boundary stays the
    feed-forward's: it has 8 x 10 ms = 3.5 lag time constants to decay)."""
    interpolate: bool = False
    """Shift the feed-forward and the reference after the touchdown by the touchdown's time to the millisecond
    (linear interpolation between the control steps) instead of to the control step: the one-hop map is then
    continuous in the touchdown time to 0.1 step, where a touchdown 1 ms later across a step boundary otherwise
    moves the whole stance pulse by 10 ms (``phase_step``)."""
    apex_time: bool = False
    """Index the feed-forward and the reference before the touchdown by the time since the apex itself, c + (-v_z /
    g) / 10 ms at the hop's start (which is 0-1 ms past it, v_z in (-g 1 ms, 0]), instead of by c: without it, a hop
    that starts 0.5-1 ms past its apex lands at the fixed point's phase but in the millisecond before, and its next
    apex is up to 3.7 units off (docs/optimal_logs/closed_loop/apex_vz_1.5_0.4.log)."""

    def __post_init__(self) -> None:
        check_numbers(self)


@dataclass
class StrideModel:
    """The measured one-hop map around the optimized hop (``fit_stride_model``)."""

    s_star: np.ndarray
    """The optimized apex state (STATE_NAMES)."""
    y_star: np.ndarray
    """The target outputs: s_star and the commanded mean speed (STRIDE_OUTPUTS)."""
    y0: np.ndarray
    """The outputs of one feed-forward hop from s_star in MuJoCo."""
    a: np.ndarray
    """dy/ds (len(STRIDE_OUTPUTS), len(STATE_NAMES))."""
    b: np.ndarray
    """dy/dv (len(STRIDE_OUTPUTS), len(STRIDE_INPUTS)), v in STRIDE_STEPS units."""
    windows: dict
    """Control-step windows (start, end) of the hop's phases: descent, stance, ascent, from y0's hop."""
    reference: np.ndarray
    """The feed-forward hop's pitch and pitch rate at the start of each control step (n_ctrl, 2): the inner loop's
    reference."""
    v_star: np.ndarray = field(default_factory=lambda: np.zeros(len(STRIDE_INPUTS)))
    """The inputs of the hop at s_star (zero: the feed-forward; a MuJoCo fixed point's, ``fixed_point``)."""
    omega0: np.ndarray | None = None
    """Rotor-pair speeds / omega_max at s_star (None: the optimized hop's)."""
    gain: np.ndarray | None = None
    """Per-hop state feedback v = v_star - gain (s - s_star) (len(v_star), len(STATE_NAMES)) instead of the
    least squares (``stride_inputs``); None: the least squares."""
    arrival: dict | None = None
    """The touchdown-phase rule (with FP_INPUTS, ``phase_rule``): the foot's arrival at s_star
    (``t_ms``, since the apex) and its derivatives by the apex state and the inputs (``ds``, ``dv``) [ms]."""

    def to_json(self) -> dict:
        return {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in asdict(self).items()}

    @classmethod
    def from_json(cls, m: dict) -> StrideModel:
        """The inverse of ``to_json`` (a closed-loop record's ``model``)."""
        model = cls(**{k: (np.array(v) if isinstance(v, list) else v) for k, v in m.items()})
        model.windows = {k: (tuple(v) if isinstance(v, list) else v) for k, v in m["windows"].items()}
        return model


def record_run(record: dict, name: str = "phase rule and LQR") -> tuple[StrideModel, StrideGains]:
    """The model and gains of the run ``name`` of a fixed-point record (``drivers/fixed_point.py``'s JSON,
    docs/optimal_logs/closed_loop/fixed_point_*.json: ``runs``, each a ``closed_loop_summary``)."""
    run = record["runs"][name]
    return StrideModel.from_json(run["model"]), StrideGains(**run["gains"])


def phase_windows(contact_ms: np.ndarray, n_ctrl: int, tail_steps: int) -> dict:
    """Control-step windows of one hop from its per-millisecond contact flags: descent [1, touchdown), stance
    [touchdown, liftoff), ascent [liftoff, n_ctrl - tail_steps)."""
    idx = np.flatnonzero(np.asarray(contact_ms[: n_ctrl * CONTROL_MS]) > 0)
    if idx.size == 0:
        raise ValueError("the feed-forward hop has no stance")
    td, lo = int(idx[0]) // CONTROL_MS, int(idx[-1]) // CONTROL_MS + 1
    end = max(lo, n_ctrl - tail_steps)
    return {"descent": (1, td), "stance": (td, lo), "ascent": (lo, end), "touchdown": int(idx[0]) / CONTROL_MS}


def stride_throttle(
    c: int, u_ff: np.ndarray, state: np.ndarray, v: np.ndarray, model: StrideModel, gains: StrideGains
) -> np.ndarray:
    """The pair throttles (front, back) of control step c: the feed-forward u_ff (2,) with the hop's inputs v
    (STRIDE_INPUTS, in STRIDE_STEPS units) and, in the flight windows, the inner pitch loop against the reference
    shifted by the lean (descent) or ascent_pitch input; ``state`` from ``boundary_state`` at the step's start."""
    u = np.array(u_ff, np.float64)
    ref = _row(model.reference, c)
    dv = np.asarray(v, np.float64) * FP_STEPS[: len(v)]
    (d0, d1), (s0, s1), (a0, a1) = model.windows["descent"], model.windows["stance"], model.windows["ascent"]
    pulse, stance_diff, lean, ascent_pitch = dv[: len(STRIDE_INPUTS)]  # STRIDE_INPUTS, in its order
    if s0 <= c < a1:
        u *= 1.0 + pulse
    if s0 <= c < s1:
        u += np.array([stance_diff, -stance_diff])
    if len(dv) > BRAKE and s0 + BRAKE_WINDOW[0] <= c < s0 + BRAKE_WINDOW[1]:
        u += dv[BRAKE]
    if len(dv) > DESCENT and d0 <= c < s0 + BRAKE_WINDOW[0]:
        u += dv[DESCENT]
    if d0 <= c < d1 or a0 <= c < a1:
        offset = lean if c < d1 else ascent_pitch
        d = gains.pitch * (state[0] - ref[0] - offset) + gains.pitch_rate * (state[1] - ref[1])
        u += np.array([d, -d])  # front thrust lowers the pitch: a body pitched past its reference gets more of it
    return np.clip(u, 0.0, 1.0)


def boundary_state(joint_q: np.ndarray, joint_qd: np.ndarray) -> np.ndarray:
    """STATE_NAMES, v_z, roll [rad], roll rate [rad/s] and v_y [m/s] of a state (joint_q (8,), joint_qd (7,) as
    ``HopperSim.reset`` takes them)."""
    q, qd = np.asarray(joint_q, np.float64), np.asarray(joint_qd, np.float64)
    roll, pitch, _ = euler_zyx(q[3:7])
    return np.array([pitch, qd[4], qd[0], q[2], qd[2], roll, qd[3], qd[1]])


def with_roll_loop(
    pair: np.ndarray, c: int, state: np.ndarray, model: StrideModel, gains: StrideGains, group, side
) -> np.ndarray:
    """Per-rotor throttles (4,): the pair throttles (front, back) on each rotor (``group``: 0 front, 1 back) and, in
    the flight windows, a left-minus-right differential against roll (reference 0: the planar hop), ``side`` +1 for
    the rotors at +y. Without it the lateral mode, which the planar problem never sees, grows about 30x per hop
    from round-off and tips the body over within 7 hops even in place (docs/OPTIMAL.md)."""
    (d0, d1), (a0, a1) = model.windows["descent"], model.windows["ascent"]
    u = np.asarray(pair, np.float64)[np.asarray(group)]
    if d0 <= c < d1 or a0 <= c < a1:
        ref = gains.roll_lean * state[7] if c < d1 else 0.0
        d = gains.roll * (state[5] - ref) + gains.roll_rate * state[6]
        u = u - d * np.asarray(side)  # thrust at +y rolls the body positive: a body rolled positive gets less there
    return np.clip(u, 0.0, 1.0)


def phase_step(c: int, touchdown: float | None, touchdown_ref: float, interpolate: bool = False) -> float:
    """The feed-forward's control step at control step c of a MuJoCo hop: the time since the apex until the
    touchdown (held at the step of the optimized hop's touchdown, ``touchdown_ref``, if the foot lands late), then
    the time since the touchdown, from the optimized hop's: the stance pulse stays timed to the stance. Touchdowns
    in control steps since the apex (``ApexHopper.hop``); ``interpolate``: shifted by the touchdown time itself (a
    fractional step), else by whole steps (the control steps in which the two touchdowns fall)."""
    if touchdown is None:
        return min(c, math.floor(touchdown_ref))
    if interpolate:
        return touchdown_ref + c - touchdown
    return math.floor(touchdown_ref) + c - math.floor(touchdown)


def descent_input(v_d: float, shift_ms: float, h_d: float) -> float:
    """The descent input that moves the arrival by shift_ms, or by a millisecond more (the same phase) where that
    would need a negative input: on a feed-forward that is zero in the descent, a negative one is clipped away."""
    v = v_d + shift_ms / h_d
    if v >= -DESCENT_SLACK:  # a float32 start a hair off s* must not move the arrival by a whole millisecond
        return max(v, 0.0)
    return v_d + (shift_ms + math.ceil(-v * h_d)) / h_d


def phase_rule(arrival: dict, ds: np.ndarray, dv: np.ndarray, vz: float = 0.0) -> np.ndarray:
    """The inputs dv (from v*) with the "descent" input changed so that the predicted arrival t* + G ds + H dv moves
    to the nearest time of the fixed point's phase (t* + an integer number of ms): by at most half a millisecond, or
    to the next one where the nearest would need a negative descent input (``descent_input``; ``arrival["v_star"]``: the
    fixed point's descent input; ``arrival["vz"]``, where measured: the arrival's derivative by the start's v_z,
    which ``vz`` moves it by). Unchanged where the descent input does not move the arrival."""
    g, h = np.asarray(arrival["ds"]), np.asarray(arrival["dv"])
    out = np.array(dv, np.float64)
    if h[DESCENT] <= 0.0:
        return out
    shift = float(g @ ds + h @ dv) + float(arrival.get("vz", 0.0)) * vz  # predicted arrival - t* [ms]
    v_star = float(arrival.get("v_star", 0.0))
    out[DESCENT] = descent_input(v_star + out[DESCENT], round(shift) - shift, h[DESCENT]) - v_star
    return out


def _row(table: np.ndarray, k: float) -> np.ndarray:
    """Row k of a per-control-step table, linearly interpolated at a fractional k, zero past its end."""
    i = math.floor(k)
    if i + 1 >= len(table):
        return np.asarray(table[i]) if i < len(table) else np.zeros(table.shape[1:])
    w = k - i
    return np.asarray(table[i]) if w == 0.0 else (1.0 - w) * table[i] + w * table[i + 1]


def _one_hop(
    hopper, solution: HopSolution, s, omega_pair, throttle, windows: dict | None = None, interpolate: bool = False
) -> dict:
    """One MuJoCo hop from the apex state s with ``throttle(k, u_ff, state)`` -> pair throttles (k the phase step,
    ``phase_step`` with the windows' touchdown, or the time since the apex without windows): its outputs
    (STRIDE_OUTPUTS) and the hop (``ApexHopper.hop``)."""
    u_ff = throttles(solution.x, solution.n_ctrl, np.array([0, 1]))
    hopper.reset(*start_state(s), omega_pair)
    td = windows["touchdown"] if windows else None

    def step(c, c_td, q, qd):
        k = c if td is None else phase_step(c, c_td, td, interpolate)
        return throttle(k, _ff(u_ff, k), boundary_state(q, qd))

    hop = hopper.hop(step, 2 * solution.n_ctrl)
    q, qd, _ = hopper.state()
    return {"y": np.concatenate([boundary_state(q, qd)[:4], [q[0] / hop["duration_s"]]]), "hop": hop}


def _ff(u_ff: np.ndarray, c: float) -> np.ndarray:
    """The feed-forward of control step c (interpolated at a fractional c); zero past the optimized hop's end (a
    longer hop in MuJoCo)."""
    return _row(u_ff, c)


def base_model(solution: HopSolution, gains: StrideGains, hopper) -> StrideModel:
    """The ``StrideModel`` without its map (A = B = 0): the optimized apex as s_star, and the phase windows and the
    inner loop's reference from one feed-forward hop from it in MuJoCo (its outputs as y0)."""
    from hopnewton.tools.optimal.replay import apex_state

    q0, qd0, om0 = apex_state(solution)
    s_star = boundary_state(q0, qd0)[:4]
    nominal = _one_hop(hopper, solution, s_star, om0, lambda c, u_ff, _s: u_ff)
    hop = nominal["hop"]
    n = max(hop["steps"], solution.n_ctrl)
    rows = np.minimum(np.maximum(np.arange(n) * CONTROL_MS - 1, 0), len(hop["pitch"]) - 1)  # each step's start
    rate = np.gradient(hop["pitch"], MOTOR_DT_S)
    reference = np.column_stack([hop["pitch"][rows], rate[rows]])
    reference[0] = s_star[:2]
    windows = phase_windows(hop["contact"], solution.n_ctrl, gains.tail_steps)
    y_star = np.concatenate([s_star, [solution.vx_cmd_m_s]])
    zeros = np.zeros((len(STRIDE_OUTPUTS), len(STATE_NAMES)))
    return StrideModel(s_star, y_star, nominal["y"], zeros, zeros.copy(), windows, reference)


def controlled_step(solution: HopSolution, v: np.ndarray, model: StrideModel, gains: StrideGains, hopper):
    """The throttle function of one hop for ``ApexHopper.hop`` (or ``hop_batch``) under the inputs v: the
    feed-forward at the phase step (``phase_step``), ``stride_throttle``'s inputs and inner loop, the roll loop."""
    u_ff = throttles(solution.x, solution.n_ctrl, np.array([0, 1]))
    td_ref = model.windows["touchdown"]
    since = [0.0]  # the time from the apex to the hop's start [control steps] (``StrideGains.apex_time``)

    def step(c, touchdown, q, qd):
        if c == 0 and gains.apex_time:
            since[0] = max(0.0, -float(qd[2]) / G) / (CONTROL_MS * MOTOR_DT_S)
        k = phase_step(c + since[0] if touchdown is None else c, touchdown, td_ref, gains.interpolate)
        state = boundary_state(q, qd)
        pair = stride_throttle(k, _ff(u_ff, k), state, v, model, gains)
        return with_roll_loop(pair, k, state, model, gains, hopper.group, hopper.side)

    return step


def hop_outputs(q: np.ndarray, qd: np.ndarray, duration_s: float) -> np.ndarray:
    """STRIDE_OUTPUTS of a hop from x = 0 that ended at the state (q, qd) after ``duration_s``."""
    return np.concatenate([boundary_state(q, qd)[:4], [q[0] / duration_s]])


def fit_stride_model(
    solution: HopSolution, gains: StrideGains | None = None, hopper=None, device: str = "cpu", log=None
) -> StrideModel:
    """The one-hop map around the optimized hop in MuJoCo, inner loop included, by forward differences: 2 +
    len(STATE_NAMES) + len(STRIDE_INPUTS) one-hop runs (``StrideModel``)."""
    from hopnewton.tools.optimal.apex_hops import ApexHopper
    from hopnewton.tools.optimal.replay import apex_state

    gains = gains or StrideGains()
    hopper = hopper or ApexHopper(device)
    om0 = apex_state(solution)[2]
    model = base_model(solution, gains, hopper)
    s_star, y_star = model.s_star, model.y_star

    def run(s: np.ndarray, v: np.ndarray) -> np.ndarray:
        hopper.reset(*start_state(s), om0)
        hop = hopper.hop(controlled_step(solution, v, model, gains, hopper), 2 * solution.n_ctrl)
        return hop_outputs(*hopper.state()[:2], hop["duration_s"])

    zero = np.zeros(len(STRIDE_INPUTS))
    y0 = run(s_star, zero)  # the inner loop against its own reference
    for k, step in enumerate(STATE_STEPS):
        model.a[:, k] = (run(s_star + step * np.eye(len(STATE_NAMES))[k], zero) - y0) / step
    for k in range(len(STRIDE_INPUTS)):
        model.b[:, k] = run(s_star, np.eye(len(STRIDE_INPUTS))[k]) - y0
    model.y0 = y0
    if log is not None:
        off = np.round((y0 - y_star) / OUTPUT_SCALES, 2)
        log(f"  stride model: the feed-forward hop's outputs - targets {off} units")
    return model


def stride_inputs(model: StrideModel, s: np.ndarray, gains: StrideGains) -> np.ndarray:
    """The inputs v for the next hop from the boundary state s: the bounded damped least squares of the module
    docstring."""
    from scipy.optimize import lsq_linear

    v_star = np.asarray(model.v_star, np.float64)
    if gains.max_input == 0.0:  # the feed-forward alone (and the fixed point's inputs)
        return v_star.copy()
    ds = np.asarray(s[:4]) - model.s_star
    if model.gain is not None:
        v = v_star - gains.feedback * (np.asarray(model.gain) @ ds)
        if model.arrival is not None:
            v = phase_rule(model.arrival, ds, v - v_star, float(s[4]) if len(s) > 4 else 0.0) + v_star
        return np.clip(v, -gains.max_input, gains.max_input)
    target = model.y_star - np.array([0.0, 0.0, 0.0, gains.apex_margin_m, 0.0])
    predicted = model.y0 - target + gains.feedback * (model.a @ ds)
    w = 1.0 / OUTPUT_SCALES
    n = model.b.shape[1]
    lhs = np.vstack([w[:, None] * model.b, math.sqrt(gains.damping) * np.eye(n)])
    rhs = np.concatenate([-w * predicted, np.zeros(n)])
    bounds = (-gains.max_input - v_star, gains.max_input - v_star)
    return v_star + lsq_linear(lhs, rhs, bounds=bounds).x


def closed_loop(
    solution: HopSolution,
    hops: int,
    gains: StrideGains | None = None,
    device: str = "cpu",
    model: StrideModel | None = None,
    log=None,
) -> dict:
    """``hops`` hops in MuJoCo from the optimized apex state under the stride controller (``gains``; ``model`` fitted
    if not given): per hop its power, residuals (RESIDUAL_NAMES, against the hop's start apex, the mean speed over
    its duration), duration and inputs, and the traces of all hops (``summary``: ``closed_loop_summary``)."""
    from hopnewton.tools.optimal.apex_hops import ApexHopper
    from hopnewton.tools.optimal.replay import apex_state

    gains = gains or StrideGains()
    hopper = ApexHopper(device)
    model = model or fit_stride_model(solution, gains, hopper, device, log)
    if model.omega0 is None:
        hopper.reset(*apex_state(solution))
    else:  # a fixed point's apex
        hopper.reset(*start_state(model.s_star), model.omega0)
    per_hop, traces = [], []
    for _ in range(hops):
        start = hopper.state()
        v = stride_inputs(model, boundary_state(*start[:2])[:5], gains)
        hop = hopper.hop(controlled_step(solution, v, model, gains, hopper), 2 * solution.n_ctrl)
        end = hopper.state()
        per_hop.append(hop_record(hop, start, end, v, solution))
        traces.append(hop)
        if per_hop[-1]["fell"]:
            break
    out = hop_traces(traces)
    out["summary"] = closed_loop_summary(per_hop, solution, gains, model, hops)
    return out


def hop_traces(traces: list[dict]) -> dict:
    """The traces of consecutive ``ApexHopper.hop`` hops as one run, with its time ``t_s`` [s]."""
    out = {k: np.concatenate([h[k] for h in traces]) for k in traces[0] if isinstance(traces[0][k], np.ndarray)}
    out["t_s"] = np.arange(1, len(out["contact"]) + 1) * MOTOR_DT_S
    return out


def hop_record(hop: dict, start, end, v: np.ndarray, solution: HopSolution) -> dict:
    """One closed-loop hop's results (an ``ApexHopper.hop`` from the state ``start`` to ``end``, ``hopper.state()``'s,
    under the inputs v): its power, residual (``replay.hop_residual``) and worst scaled residual, peak height,
    whether it fell."""
    from hopnewton.tools.optimal.replay import hop_residual

    residual = hop_residual(*start, *end, hop["duration_s"], solution.vx_cmd_m_s, solution.z_m)
    return {
        "mean_power_w": hop["energy_j"] / hop["duration_s"],
        "energy_j": hop["energy_j"],
        "duration_s": hop["duration_s"],
        "residual": dict(zip(RESIDUAL_NAMES, residual.tolist(), strict=True)),
        "max_scaled_residual": float(np.max(np.abs(residual / RESIDUAL_SCALES))),
        "max_height_m": float(hop["pos_w"][:, 2].max()),
        "fell": bool(hop["fell"] or not hop["apex"]),
        "inputs": np.asarray(v).tolist(),
    }


def closed_loop_summary(per_hop: list[dict], solution: HopSolution, gains, model, hops: int) -> dict:
    """The JSON record of a closed-loop run: per hop its results, the mean power over the hops before the first fall
    (energy over time) and its excess over the floor, how many hops closed (every residual below one unit)."""
    kept = [h for h in per_hop if not h["fell"]]
    mean_w = sum(h["energy_j"] for h in kept) / sum(h["duration_s"] for h in kept) if kept else float("nan")
    return {
        "hops": hops,
        "hops_run": len(per_hop),
        "fell": any(h["fell"] for h in per_hop),
        "mean_power_w": mean_w,
        "floor_w": solution.mean_power_w,
        "excess_over_floor": mean_w / solution.mean_power_w - 1.0,
        "max_scaled_residual_per_hop": [h["max_scaled_residual"] for h in per_hop],
        "periodic_hops": sum(h["max_scaled_residual"] < 1.0 for h in per_hop),
        "per_hop": per_hop,
        "gains": asdict(gains),
        "model": model.to_json(),
    }
