"""The hop's start past its apex (``StrideGains.apex_time``, the phase rule's v_z term) and the per-hop shooting
(studies/optimal/shooting.py) on the toy in-place hop."""

import numpy as np
import pytest

from studies.tests.toys import toy_hop


def test_phase_rule_counts_the_start_past_the_apex():
    """A start with v_z < 0 (the hop's first millisecond past its apex) moves the predicted arrival by
    arrival["vz"] v_z, and the rule puts that arrival back on the fixed point's phase, by at most half a millisecond;
    without the key the rule is as before."""
    from studies.optimal.closed_loop import DESCENT, phase_rule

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
    from hopnewton.tools.optimal.problem import throttles
    from studies.optimal.closed_loop import (
        StrideGains,
        _ff,
        base_model,
        boundary_state,
        controlled_step,
        stride_throttle,
        with_roll_loop,
    )

    sol, gains = toy_hop(), StrideGains(interpolate=True, pitch=0.1, pitch_rate=0.0)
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
    from hopnewton.tools.optimal.replay import apex_state
    from studies.optimal.closed_loop import (
        FP_INPUTS,
        OUTPUT_SCALES,
        StrideGains,
        base_model,
        controlled_step,
        hop_outputs,
    )
    from studies.optimal.shooting import ShootingConfig, shooting_closed_loop

    sol, gains = toy_hop(), StrideGains(interpolate=True, roll_lean=0.5)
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
