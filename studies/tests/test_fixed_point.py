"""MuJoCo's own fixed point (studies/optimal/fixed_point.py) on the toy hop, and the batched hopper it runs on."""

import numpy as np
import pytest

from studies.tests.toys import toy_hop


def test_hop_batch_runs_each_env_as_its_own_hop():
    """Two envs of one batched ApexHopper, from different apexes and with different inputs, run different hops, and
    the second ends where a single-env hop from its apex with its inputs ends (same state, energy, duration), with
    the foot's arrival between the last millisecond above the ground and the first at or below it."""
    from hopnewton.tools.optimal.apex_hops import ApexHopper, start_state
    from hopnewton.tools.optimal.replay import apex_state
    from studies.optimal.closed_loop import StrideGains, base_model, controlled_step

    sol, gains = toy_hop(), StrideGains(interpolate=True)
    batch = ApexHopper(num_envs=2)
    model = base_model(sol, gains, batch)
    om = apex_state(sol)[2]
    starts = [model.s_star, model.s_star + np.array([0.01, 0.0, 0.05, 0.003])]
    inputs = [np.zeros(6), np.array([2.0, 1.0, 0.0, 0.0, 1.0, 1.0])]
    states = [start_state(s) for s in starts]
    batch.reset(np.stack([q for q, _ in states]), np.stack([qd for _, qd in states]), om)
    hops = batch.hop_batch([controlled_step(sol, v, model, gains, batch) for v in inputs], 2 * sol.n_ctrl)
    single = ApexHopper()
    for (q, qd), v, h in list(zip(states, inputs, hops, strict=True))[1:]:  # the perturbed one, with inputs
        single.reset(q, qd, om)
        ref = single.hop(controlled_step(sol, v, model, gains, single), 2 * sol.n_ctrl)
        q1, qd1, _ = single.state()
        assert h["apex"] and ref["apex"] and h["duration_s"] == ref["duration_s"]
        np.testing.assert_allclose(h["q"], q1, atol=1e-6)
        np.testing.assert_allclose(h["qd"], qd1, atol=1e-5)
        assert h["energy_j"] == pytest.approx(ref["energy_j"], rel=1e-5)
        k = int(h["arrival_ms"])  # the first millisecond with the foot at or below the ground, 0-based
        foot = ref["foot_height_m"]
        assert foot[k] <= 0.0 < foot[k - 1] and np.all(foot[: k - 1] > 0.0)
    assert hops[0]["energy_j"] != pytest.approx(hops[1]["energy_j"], rel=1e-3)


def test_fixed_point_iteration_sets_the_touchdown_phase_and_lowers_the_residual():
    """The MuJoCo fixed point on the toy hop (its apex sinks by three units a hop, its foot lands at phase 0.49 of
    MuJoCo's step against the target 0.75): the descent input moves the arrival onto the target phase first, then
    a Levenberg-Marquardt step lowers the height residual; the worst of the residuals it solves falls by a third."""
    from studies.optimal.fixed_point import PERIODIC, FixedPointConfig, find_fixed_point

    _model, history = find_fixed_point(toy_hop(), cfg=FixedPointConfig(iterations=3, batch=10))

    def worst(h):
        return max(abs(v) for v in list(h["residual"].values())[: PERIODIC + 1])

    first, last = history[0], history[-1]
    assert abs(first["residual"]["phase"]) > 2.0 and abs(last["residual"]["phase"]) < 0.5, history
    assert abs(last["residual"]["z"]) < abs(first["residual"]["z"]) - 0.1
    assert worst(last) < 0.67 * worst(first)
