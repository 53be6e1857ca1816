"""The stride controller (studies/optimal/closed_loop.py): its phases, throttles, roll loop and per-hop inputs on a
made-up one-hop model, the toy hop held in MuJoCo, the touchdown-phase rule, the LQR path's feedback, and the model's
JSON round trip."""

import json

import numpy as np
import pytest


def _stride_model(n_ctrl: int = 20, seed: int = 0):
    """A StrideModel with made-up phases, reference and map (a stance at steps 8-12)."""
    from studies.optimal.closed_loop import STATE_NAMES, STRIDE_INPUTS, STRIDE_OUTPUTS, StrideModel

    rng = np.random.default_rng(seed)
    no, ns, ni = len(STRIDE_OUTPUTS), len(STATE_NAMES), len(STRIDE_INPUTS)
    windows = {"descent": (1, 8), "stance": (8, 12), "ascent": (12, 16)}
    reference = np.column_stack([np.linspace(-0.3, 0.3, n_ctrl), np.full(n_ctrl, 2.0)])
    s_star = np.array([0.1, -2.0, 1.0, 0.4])
    y_star = np.concatenate([s_star, [1.0]])
    y0 = y_star + rng.normal(0.0, 0.02, no)
    return StrideModel(
        s_star, y_star, y0, rng.normal(0, 0.5, (no, ns)), rng.normal(0, 0.05, (no, ni)), windows, reference
    )


def test_phase_windows_and_the_touchdown_phase():
    """The hop's phases from its contact flags; the feed-forward's step runs on from the apex until the touchdown,
    waits at the step before the optimized touchdown if the foot lands late, and then runs from the touchdown."""
    from studies.optimal.closed_loop import phase_step, phase_windows

    contact = np.zeros(200, int)
    contact[83:121] = 1  # touchdown in control step 8, last contact in step 12
    windows = phase_windows(contact, 20, 5)
    assert windows == {"descent": (1, 8), "stance": (8, 13), "ascent": (13, 15), "touchdown": 8.3}
    with pytest.raises(ValueError, match="no stance"):
        phase_windows(np.zeros(200, int), 20, 5)
    assert [phase_step(c, None, 8.3) for c in (0, 5, 8, 12)] == [0, 5, 8, 8]  # late touchdown: held
    assert [phase_step(c, 6.4, 8.3) for c in (7, 8, 10)] == [9, 10, 12]  # early touchdown: the stance pulse moves up
    assert phase_step(9, 8.3, 8.3) == 9  # on time: the optimized hop's own step
    # interpolated: shifted by the touchdown time itself, the same before the touchdown
    assert phase_step(10, 6.4, 8.3, interpolate=True) == pytest.approx(11.9)
    assert phase_step(10, 8.3, 8.3, interpolate=True) == 10.0 and phase_step(5, None, 8.3, interpolate=True) == 5


def test_stride_throttle_signs_windows_and_clipping():
    """In flight, a body pitched past the reference gets more front than back thrust (front thrust pitches it back),
    the lean input shifts that reference only in the descent; the pulse scale acts from touchdown to the end of the
    ascent; the throttles stay in [0, 1]; in stance there is no pitch feedback."""
    from studies.optimal.closed_loop import STRIDE_STEPS, StrideGains, stride_throttle

    model, gains = _stride_model(), StrideGains()
    zero = np.zeros(4)
    ff = np.array([0.2, 0.2])
    state = np.array([model.reference[3, 0] + 0.05, model.reference[3, 1], 1.0, 0.3, -1.0])
    u = stride_throttle(3, ff, state, zero, model, gains)
    assert u[0] > ff[0] > u[1] and u[0] - ff[0] == pytest.approx(gains.pitch * 0.05)
    np.testing.assert_allclose(stride_throttle(10, ff, state, zero, model, gains), ff)  # stance: feed-forward
    lean = np.array([0.0, 0.0, 5.0, 0.0])  # the descent's reference 0.05 rad higher: the error vanishes
    np.testing.assert_allclose(stride_throttle(3, ff, state, lean, model, gains), ff, atol=1e-12)
    at_14 = stride_throttle(14, ff, state, zero, model, gains)
    np.testing.assert_allclose(stride_throttle(14, ff, state, lean, model, gains), at_14, atol=1e-12)  # not in ascent
    pulse = np.array([2.0, 0.0, 0.0, 0.0])
    on_ref = np.array([*model.reference[10], 1.0, 0.3, 0.0])
    np.testing.assert_allclose(stride_throttle(10, ff, on_ref, pulse, model, gains), ff * (1 + 2 * STRIDE_STEPS[0]))
    np.testing.assert_allclose(stride_throttle(3, ff, state, pulse, model, gains), u)  # no pulse in the descent
    far = np.array([model.reference[3, 0] + 10.0, model.reference[3, 1], 1.0, 0.3, -1.0])
    assert np.all(stride_throttle(3, np.array([0.9, 0.05]), far, zero, model, gains) == [1.0, 0.0])


def test_roll_loop_sign_and_windows():
    """A body rolled positive (or rolling positive) in flight gets less thrust on its +y rotors and more on its -y
    ones, the pairs' front/back split kept; in stance the rotors get the pair throttles alone; clipped to [0, 1]."""
    from studies.optimal.closed_loop import StrideGains, with_roll_loop

    model, gains = _stride_model(), StrideGains()
    group, side = np.array([0, 1, 1, 0]), np.array([-1.0, -1.0, 1.0, 1.0])
    pair = np.array([0.3, 0.1])
    level = np.array([0.0, 0.0, 1.0, 0.3, 0.0, 0.0, 0.0, 0.0])
    np.testing.assert_allclose(with_roll_loop(pair, 3, level, model, gains, group, side), pair[group])
    rolled = level.copy()
    rolled[5], rolled[6] = 0.02, 0.5
    u = with_roll_loop(pair, 3, rolled, model, gains, group, side)
    d = gains.roll * 0.02 + gains.roll_rate * 0.5
    np.testing.assert_allclose(u, pair[group] - d * side)
    assert u[2] < pair[1] < u[1] and u[3] < pair[0] < u[0]
    np.testing.assert_allclose(with_roll_loop(pair, 10, rolled, model, gains, group, side), pair[group])  # stance
    far = level.copy()
    far[5] = 10.0
    assert np.all(with_roll_loop(pair, 3, far, model, gains, group, side) == [1.0, 1.0, 0.0, 0.0])


def test_stride_inputs_reduce_the_predicted_residual_within_bounds():
    """The per-hop least squares: its inputs lower the linear model's scaled residual below doing nothing, stay
    within +-max_input, shrink with the damping, and are zero with max_input = 0 (the feed-forward alone)."""
    from studies.optimal.closed_loop import OUTPUT_SCALES, StrideGains, stride_inputs

    model = _stride_model(seed=3)
    s = model.s_star + np.array([0.01, 0.1, -0.02, 0.002])

    def predicted(v):
        return np.linalg.norm((model.y0 - model.y_star + model.a @ (s - model.s_star) + model.b @ v) / OUTPUT_SCALES)

    v = stride_inputs(model, s, StrideGains(damping=1e-6, max_input=1e3))
    assert predicted(v) < 0.5 * predicted(np.zeros(4))
    bounded = stride_inputs(model, s, StrideGains(damping=1e-6, max_input=2.0))
    assert np.all(np.abs(bounded) <= 2.0 + 1e-9) and predicted(bounded) <= predicted(np.zeros(4))
    damped = stride_inputs(model, s, StrideGains(damping=100.0, max_input=1e3))
    assert np.linalg.norm(damped) < np.linalg.norm(v)
    assert np.all(stride_inputs(model, s, StrideGains(max_input=0.0)) == 0.0)
    with pytest.raises(ValueError, match="damping"):
        StrideGains(damping=-1.0)


def test_the_stride_controller_holds_a_toy_hop_that_drifts_open_loop():
    """A low in-place hop from the heuristic start (not optimized: its stance pulse is too weak to keep the apex
    height) in MuJoCo, apex to apex: open loop the apex sinks hop after hop; under the stride controller (its
    one-hop model measured in MuJoCo first) the second hop's apex stays within a third of the open loop's error, and
    the extra pulse costs power."""
    from hopnewton.tools.optimal.problem import HopSolution, control_steps, initial_guess, passive_period_s
    from studies.optimal.closed_loop import StrideGains, closed_loop, fit_stride_model

    z = 0.25
    n = control_steps(passive_period_s(z))
    sol = HopSolution(0.0, z, n, initial_guess(n, z, 0.0), 1.0, np.zeros(10), 0.0, 0.0, 0, 0.0)
    model = fit_stride_model(sol)
    open_loop = closed_loop(sol, 2, StrideGains(pitch=0.0, pitch_rate=0.0, max_input=0.0), model=model)["summary"]
    closed = closed_loop(sol, 2, model=model)["summary"]
    z_open = [h["residual"]["z"] for h in open_loop["per_hop"]]
    z_closed = [h["residual"]["z"] for h in closed["per_hop"]]
    assert z_open[1] < z_open[0] < -0.01, z_open  # the open loop sinks: more than 2 units per hop
    assert abs(z_closed[1]) < abs(z_open[1]) / 3, (z_open, z_closed)
    assert not closed["fell"] and closed["hops_run"] == 2
    assert all(h["duration_s"] > 0.5 * sol.period_s for h in closed["per_hop"])
    assert closed["per_hop"][1]["inputs"][0] > 0.0  # a stronger stance pulse
    assert closed["mean_power_w"] > open_loop["mean_power_w"]


def test_phase_rule_moves_the_arrival_to_the_fixed_points_phase():
    """The descent input puts the predicted arrival on the fixed point's phase: to the nearest such time (at most
    half a millisecond away), or a millisecond later where the nearest would need a negative descent input (clipped
    away on a descent without feed-forward); nothing where the descent input does not move the arrival."""
    from studies.optimal.closed_loop import DESCENT, phase_rule

    arrival = {"ds": [0.0, 0.0, 0.0, 500.0], "dv": [0.0, 0.0, 0.3, 0.0, 0.0, 2.0], "v_star": 1.0}
    h = np.asarray(arrival["dv"])
    for dz, lean in [(0.0004, 0.0), (-0.0007, 1.0), (0.0013, -2.0)]:
        ds, dv = np.array([0.0, 0.0, 0.0, dz]), np.array([0.0, 0.0, lean, 0.0, 0.0, 0.0])
        out = phase_rule(arrival, ds, dv)
        shift = 500.0 * dz + h @ out
        assert abs(shift - round(shift)) < 1e-9 and abs(shift - (500.0 * dz + h @ dv)) <= 0.5 + 1e-9
        np.testing.assert_allclose(np.delete(out, DESCENT), np.delete(dv, DESCENT))
    low = dict(arrival, v_star=0.0)  # no room below: the next phase, later
    out = phase_rule(low, np.array([0.0, 0.0, 0.0, 0.0004]), np.zeros(6))
    assert out[DESCENT] >= 0.0 and 500.0 * 0.0004 + h @ out == pytest.approx(1.0)
    flat = dict(arrival, dv=[0.0] * 6)
    np.testing.assert_allclose(phase_rule(flat, np.array([0.0, 0.0, 0.0, 0.0004]), np.ones(6)), np.ones(6))


def test_stride_inputs_with_a_gain_feed_back_around_the_fixed_points_inputs():
    """With a gain (the LQR path): v = v* - K (s - s*) within +-max_input; v* itself at s*, and with max_input = 0."""
    from studies.optimal.closed_loop import StrideGains, stride_inputs

    model = _stride_model()
    model.v_star = np.array([1.0, -0.5, 0.2, 0.0])
    model.gain = np.arange(16.0).reshape(4, 4) / 10.0
    ds = np.array([0.01, -0.1, 0.02, 0.001])
    np.testing.assert_allclose(stride_inputs(model, model.s_star, StrideGains()), model.v_star)
    np.testing.assert_allclose(stride_inputs(model, model.s_star + ds, StrideGains()), model.v_star - model.gain @ ds)
    assert np.all(np.abs(stride_inputs(model, model.s_star + 100 * ds, StrideGains(max_input=2.0))) <= 2.0)
    np.testing.assert_allclose(stride_inputs(model, model.s_star + ds, StrideGains(max_input=0.0)), model.v_star)


def test_stride_model_json_round_trip():
    from studies.optimal.closed_loop import StrideModel

    model = StrideModel(
        s_star=np.array([0.1, 0.2, 1.5, 0.4]),
        y_star=np.array([0.1, 0.2, 1.5, 0.4, 1.5]),
        y0=np.zeros(5),
        a=np.eye(5, 4),
        b=np.ones((5, 4)),
        windows={"descent": (1, 23), "stance": (23, 35), "touchdown": 23.9},
        reference=np.zeros((60, 2)),
        gain=np.full((6, 4), 0.5),
    )
    back = StrideModel.from_json(json.loads(json.dumps(model.to_json())))
    for name in ("s_star", "y_star", "a", "b", "reference", "gain"):
        np.testing.assert_array_equal(getattr(back, name), getattr(model, name))
    assert back.windows == model.windows and isinstance(back.windows["stance"], tuple)
    assert back.omega0 is None and back.arrival is None
