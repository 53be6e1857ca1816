"""The hop's start past its apex (``StrideGains.apex_time``, the phase rule's v_z term) and the per-hop shooting
(``hopnewton/tools/optimal/shooting.py``) on the toy in-place hop of test_optimal.py."""

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest


def _toy_hop():
    """The low in-place hop from the heuristic start (not optimized; its apex sinks by about three units a hop)."""
    from hopnewton.tools.optimal.problem import HopSolution, control_steps, initial_guess, passive_period_s

    z = 0.25
    n = control_steps(passive_period_s(z))
    return HopSolution(0.0, z, n, initial_guess(n, z, 0.0), 1.0, np.zeros(10), 0.0, 0.0, 0, 0.0)


def test_phase_rule_counts_the_start_past_the_apex():
    """A start with v_z < 0 (the hop's first millisecond past its apex) moves the predicted arrival by
    arrival["vz"] v_z, and the rule puts that arrival back on the fixed point's phase, by at most half a millisecond;
    without the key the rule is as before."""
    from hopnewton.tools.optimal.closed_loop import DESCENT, phase_rule

    arrival = {"ds": [0.0, 0.0, 0.0, 500.0], "dv": [0.0, 0.0, 0.3, 0.0, 0.0, 2.0], "v_star": 1.0, "vz": 108.0}
    h = np.asarray(arrival["dv"])
    ds, dv = np.zeros(4), np.zeros(6)
    for vz in (-0.002, -0.0049, -0.0087):
        out = phase_rule(arrival, ds, dv, vz)
        shift = 108.0 * vz + h @ out
        assert abs(shift - round(shift)) < 1e-9 and abs(shift - 108.0 * vz) <= 0.5 + 1e-9
        np.testing.assert_allclose(np.delete(out, DESCENT), 0.0)
    assert phase_rule(arrival, ds, dv, -0.0087)[DESCENT] == pytest.approx((-1.0 + 108.0 * 0.0087) / 2.0)
    plain = {k: v for k, v in arrival.items() if k != "vz"}
    np.testing.assert_allclose(phase_rule(plain, ds, dv, -0.0087), phase_rule(arrival, ds, dv, 0.0))


def test_apex_time_indexes_the_descent_by_the_time_since_the_apex():
    """With apex_time, a hop that starts v_z / g past its apex takes, before the touchdown, the feed-forward and the
    reference of that much later (interpolated); after the touchdown, and without apex_time, the control step's."""
    from dataclasses import replace

    from hopnewton.tools.optimal.apex_hops import ApexHopper, start_state
    from hopnewton.tools.optimal.closed_loop import (
        StrideGains,
        _ff,
        base_model,
        boundary_state,
        controlled_step,
        stride_throttle,
        with_roll_loop,
    )
    from hopnewton.tools.optimal.problem import throttles

    sol, gains = _toy_hop(), StrideGains(interpolate=True, pitch=0.1, pitch_rate=0.0)
    hopper = ApexHopper()
    model = base_model(sol, gains, hopper)
    model.reference[:, 0] = np.linspace(-0.5, 0.5, len(model.reference))  # a reference pitch that moves per step
    v = np.array([0.0, 0.0, 1.0, 0.0, 0.0, 3.0])  # 0.03 throttle in the descent: the inner loop is not clipped
    q, qd = start_state(np.r_[model.s_star, -9.81 * 0.0005])  # 0.5 ms past the apex: 0.05 control steps
    u_ff = throttles(sol.x, sol.n_ctrl, np.array([0, 1]))
    state = boundary_state(q, qd)

    def expected(k, g):
        pair = stride_throttle(k, _ff(u_ff, k), state, v, model, g)
        return with_roll_loop(pair, k, state, model, g, hopper.group, hopper.side)

    timed = replace(gains, apex_time=True)
    step = controlled_step(sol, v, model, timed, hopper)
    step(0, None, q, qd)
    c = model.windows["descent"][0] + 2
    np.testing.assert_allclose(step(c, None, q, qd), expected(c + 0.05, timed), atol=1e-12)
    assert not np.allclose(expected(c + 0.05, timed), expected(c, timed))
    td = model.windows["touchdown"]
    np.testing.assert_allclose(step(c + 8, td + 0.3, q, qd), expected(c + 8 - 0.3, timed), atol=1e-12)
    plain = controlled_step(sol, v, model, gains, hopper)
    plain(0, None, q, qd)
    np.testing.assert_allclose(plain(c, None, q, qd), expected(c, gains), atol=1e-12)


def test_shooting_plans_each_hop_in_mujoco_and_holds_the_toy_hop():
    """From the toy hop's apex (its feed-forward alone sinks the next apex by about three units), the per-hop
    solve finds inputs whose planned next apex is the main hopper's to 1e-4 units (the planning envs run the same
    hop), closer to the target than the feed-forward's, and two hops under it stay within a unit in height."""
    from hopnewton.tools.optimal.apex_hops import ApexHopper, start_state
    from hopnewton.tools.optimal.closed_loop import (
        FP_INPUTS,
        OUTPUT_SCALES,
        StrideGains,
        base_model,
        controlled_step,
        hop_outputs,
    )
    from hopnewton.tools.optimal.replay import apex_state
    from hopnewton.tools.optimal.shooting import ShootingConfig, shooting_closed_loop

    sol, gains = _toy_hop(), StrideGains(interpolate=True, roll_lean=0.5)
    hopper = ApexHopper()
    model = base_model(sol, gains, hopper)
    model.v_star, model.omega0 = np.zeros(len(FP_INPUTS)), apex_state(sol)[2]
    model.gain = np.zeros((len(FP_INPUTS), 4))
    model.arrival = {"ds": [0.0] * 4, "dv": [0.0] * len(FP_INPUTS), "v_star": 0.0}  # no phase rule
    hopper.reset(*start_state(model.s_star), model.omega0)
    hop = hopper.hop(controlled_step(sol, model.v_star, model, gains, hopper), 2 * sol.n_ctrl)
    open_loop = (hop_outputs(*hopper.state()[:2], hop["duration_s"]) - model.y_star) / OUTPUT_SCALES
    assert open_loop[3] < -2.0  # the apex sinks
    summary = shooting_closed_loop(sol, 2, model, gains, ShootingConfig(iterations=2, batch=8))["summary"]
    assert summary["hops_run"] == 2 and not summary["fell"]
    for h in summary["per_hop"]:
        np.testing.assert_allclose(h["achieved_units"], h["plan"]["predicted_units"], atol=1e-4)
        assert abs(h["achieved_units"][3]) < 1.0
    first = summary["per_hop"][0]["achieved_units"]
    assert np.sum(np.square(first)) < np.sum(np.square(open_loop))


def _fake_fixed_point(calls):
    """A stand-in for ``fixed_point.fixed_point_model`` on the toy hop (its apex and inputs as the fixed point's, no
    phase rule, no gain) that records what it was asked."""

    def fake(solution, gains, cfg, device, log, start):
        from hopnewton.tools.optimal.apex_hops import ApexHopper
        from hopnewton.tools.optimal.closed_loop import FP_INPUTS, base_model
        from hopnewton.tools.optimal.replay import apex_state

        calls.append({"gains": gains, "cfg": cfg, "start": start})
        model = base_model(solution, gains, ApexHopper(device))
        model.v_star, model.omega0 = np.zeros(len(FP_INPUTS)), apex_state(solution)[2]
        model.gain = np.zeros((len(FP_INPUTS), 4))
        model.arrival = {"ds": [0.0] * 4, "dv": [0.0] * len(FP_INPUTS), "v_star": 0.0}
        return model, {"fixed_point": {"worst_periodic_units": 0.0, "power_w": 1.0}}

    return fake


def test_the_cli_plans_around_the_fixed_point_with_the_headline_settings(monkeypatch):
    """``--fixed-point --plan`` and the headline's options reach the fixed-point solve (descent start, phase,
    apex_time) and the planned hops (the roll loop) as ``shooting.HEADLINE_RUN``; one planned hop of the toy hop runs
    (its traces and the fixed point's report in the record); plain --fixed-point keeps FP_GAINS, the default config and
    start, and the LQR."""
    from hopnewton.tools.optimal import fixed_point, shooting
    from hopnewton.tools.optimal.fixed_point import FP_GAINS, FP_UNKNOWNS, FixedPointConfig
    from hopnewton.tools.optimal.optimal_hop import closed_loop_check, fixed_point_run, parse_args

    calls = []
    monkeypatch.setattr(fixed_point, "fixed_point_model", _fake_fixed_point(calls))
    argv = ["--closed-loop-hops", "1", "--fixed-point", "--fp-descent", "1", "--fp-phase", "0.87", "--apex-time"]
    args = parse_args(argv + ["--roll-gains", "0.15", "0.02", "0.3", "--plan"])
    assert fixed_point_run(args) == shooting.HEADLINE_RUN
    out = closed_loop_check(_toy_hop(), args, log=lambda *a: None)
    call = calls[-1]
    assert call["gains"] == replace(FP_GAINS, apex_time=True) and call["cfg"] == FixedPointConfig(phase=0.87)
    assert call["start"][FP_UNKNOWNS.index("descent")] == 1.0 and np.count_nonzero(call["start"]) == 1
    s = out["summary"]
    assert s["hops_run"] == 1 and "plan" in s["per_hop"][0] and s["fixed_point"]["fixed_point"]["power_w"] == 1.0
    assert (s["gains"]["roll"], s["gains"]["roll_rate"], s["gains"]["roll_lean"]) == (0.15, 0.02, 0.3)
    assert len(out["t_s"]) == len(out["contact"]) > 0

    lqr = []
    monkeypatch.setattr(shooting, "closed_loop", lambda *a: lqr.append(a) or {"summary": {}})
    plain = parse_args(["--closed-loop-hops", "3", "--fixed-point"])
    assert fixed_point_run(plain) == shooting.FixedPointRun()
    shooting.fixed_point_closed_loop(_toy_hop(), 3, fixed_point_run(plain))
    assert calls[-1]["gains"] == FP_GAINS and calls[-1]["cfg"] == FixedPointConfig() and calls[-1]["start"] is None
    assert lqr[0][1:3] == (3, FP_GAINS)


def test_stride_model_json_round_trip_and_floor_cell_lookup():
    from hopnewton.tools.optimal.closed_loop import StrideModel, floor_cell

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

    table = json.loads(Path("docs/optimal_floor.json").read_text())
    sol = floor_cell(table, 1.5, 0.4)
    assert (sol.vx_cmd_m_s, sol.z_m) == (1.5, 0.4) and sol.x.shape == (2 * sol.n_ctrl + 5,)
    with pytest.raises(ValueError, match=r"no cell \(1\.7 m/s, 0\.4 m\)"):
        floor_cell(table, 1.7, 0.4)
