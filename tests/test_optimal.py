"""The power-floor optimizer (hopnewton/tools/optimal/): its motor step against the env's float64 reference, its tape
gradient against finite differences through a touchdown, the MuJoCo replay of a toy optimization, and its CLI's
one-line errors."""

import numpy as np
import pytest
import warp as wp

from hopnewton.physics.motor import MotorConfig, motor_params, motor_substep_np
from hopnewton.tools.optimal.kernels import motor_step_kernel


def test_motor_step_is_the_env_motor_model():
    """s = sqrt(throttle) through motor_step_kernel == motor_substep_np at u = s^2, step by step (float32)."""
    cfg = MotorConfig()
    n_ctrl, steps = 3, 25
    rng = np.random.default_rng(0)
    s = rng.uniform(0.0, 1.0, size=(2, n_ctrl)).astype(np.float32)
    s[0, 1] = 0.0  # zero throttle: the square root the kernel avoids
    params = wp.array(s.ravel(), dtype=float, device="cpu")
    group = np.array([0, 1, 1, 0], np.int32)
    groups = wp.array(group, dtype=wp.int32, device="cpu")
    omega_np = np.full((1, 4), 900.0)
    omega = [wp.array(omega_np.astype(np.float32), dtype=float, device="cpu")]
    energy = wp.zeros(1, dtype=float, device="cpu")
    energy_np = 0.0
    for j in range(steps):
        c = j // 10
        nxt, thrust, p_elec = (wp.zeros((1, 4), dtype=float, device="cpu") for _ in range(3))
        wp.launch(
            motor_step_kernel,
            4,
            [params, n_ctrl, c, groups, motor_params(cfg), cfg.lag_alpha(1e-3), 1e-3],
            [omega[-1], nxt, thrust, p_elec, energy],
            device="cpu",
        )
        omega.append(nxt)
        ref = motor_substep_np((s[group, c] ** 2)[None], omega_np, 1e-3, cfg)
        omega_np = ref["omega"]
        energy_np += float(ref["energy_j"][0])
        np.testing.assert_allclose(nxt.numpy(), omega_np, rtol=1e-5)
        np.testing.assert_allclose(thrust.numpy(), ref["thrust"], rtol=1e-4)
        np.testing.assert_allclose(p_elec.numpy(), ref["p_elec"], rtol=1e-4)
    np.testing.assert_allclose(energy.numpy()[0], energy_np, rtol=1e-4)


def _check_gradient(case: int, rel: float, step: float) -> dict:
    """One of hopnewton.tools.optimal.checks.GRADIENT_CASES (the table of docs/OPTIMAL.md): tape against central FD."""
    from hopnewton.tools.optimal.checks import GRADIENT_CASES
    from hopnewton.tools.optimal.problem import gradient_check
    from hopnewton.tools.optimal.tape import HopTape

    _, n, z, vx, (front, back), state, indices, mu = GRADIENT_CASES[case]
    tape = HopTape(n, z, vx)
    x = np.concatenate([np.full(n, front), np.full(n, back), state])
    for row in gradient_check(tape, x, indices, mu=mu, step=step):
        assert row["tape"] == pytest.approx(row["fd"], rel=rel), row
    out = tape.readout()
    out["pitch_change"] = abs(2.0 * np.arcsin(out["joint_q"][-1][4]) - state[0])
    return out


def test_tape_gradient_matches_finite_differences_in_flight():
    """100 ms of pitching flight with unequal rotor pairs: every kind of coordinate (throttles, apex state).

    At step 1e-2 (the flight is smooth): at 1e-3 float32 round-off moves the differences by up to 4 % (docs/OPTIMAL.md).
    """
    out = _check_gradient(0, rel=0.02, step=1e-2)
    assert out["pitch_change"] > 0.2, "the body must pitch"


def test_tape_gradient_matches_finite_differences_through_a_hop():
    """A whole low hop (0.2 m apex, 0.3 m/s, leaning, unequal pairs): touchdown, a pitching stance, liftoff.

    A flight throttle, stance throttles of both pairs, the apex pitch and speed. 5 %: the loss has kinks (the
    damper acts only while the foot approaches, friction saturates) and is float32; a back-pair stance throttle
    is 4 % off, the others within 1 % (docs/OPTIMAL.md).
    """
    out = _check_gradient(1, rel=0.05, step=1e-3)
    assert out["foot_height_m"].min() < 0.0 < out["foot_height_m"][-1], "the hop must touch down and lift off"
    assert out["pitch_change"] > 0.05, "and pitch"


def test_a_toy_optimized_hop_replays_in_mujoco():
    """A low in-place hop, a few L-BFGS-B steps: the MuJoCo replay's power and periodicity agree with the tape's."""
    from hopnewton.tools.optimal.problem import (
        RESIDUAL_SCALES,
        SolveConfig,
        control_steps,
        initial_guess,
        passive_period_s,
        solve,
    )
    from hopnewton.tools.optimal.replay import replay
    from hopnewton.tools.optimal.tape import HopTape

    z = 0.25
    n = control_steps(passive_period_s(z))
    tape = HopTape(n, z, 0.0)
    sol = solve(tape, initial_guess(n, z, 0.0), SolveConfig(penalties=(3.0,), max_iter=10))
    rep = replay(sol, hops=1)
    hop = rep["hops"][0]
    assert sol.mean_power_w > 0.0
    assert hop["mean_power_w"] == pytest.approx(sol.mean_power_w, rel=0.05)
    assert not hop["fell"]
    tape_res = sol.residual / RESIDUAL_SCALES
    replay_res = np.array(list(hop["residual"].values())) / RESIDUAL_SCALES
    # the replay's hop closes about as well as the optimized one: within 2 units of each residual's scale
    assert np.max(np.abs(replay_res - tape_res)) < 2.0, (tape_res.round(2), replay_res.round(2))


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--vx", "-1"], "--vx must be in [0, 3]"),
        (["--z", "0.1"], "--z must be in [0.25, 1]"),
        (["--iters", "0"], "--iters and --replay-hops"),
        (["--policy", "/nonexistent/model.pt"], "not found"),
        (["--vx", "fast"], "invalid float value"),
        (["--cells", "1.5"], "invalid V:Z cell value: '1.5'"),
        (["--cells", "1.5:x"], "invalid V:Z cell value"),
        (["--cells", "5:0.4"], "--cells 5:0.4: v_x must be in [0, 3]"),
        (["--grid", "--cells", "1:0.5"], "--grid and --cells exclude each other"),
        (["--warm", "hop.json"], "--warm and --refine need --cells"),
        (["--cells", "1:0.5", "--warm", "/nonexistent/hop.json"], "--warm /nonexistent/hop.json not found"),
        (["--cells", "1:0.5", "--refine", "-1"], "--refine must be at least 0"),
        (["--floor-json", "floor.json"], "--floor-json needs --grid or --cells"),
        (["--stall-rounds", "11"], "--stall-rounds must be in [0, 10]"),
        (["--restore-steps", "-1"], "--restore-steps must be in [0, 100]"),
    ],
)
def test_bad_input_is_one_line(argv, message, capsys):
    from hopnewton.tools.optimal.optimal_hop import main

    try:
        rc = main(argv)
    except SystemExit as exc:  # argparse's own errors exit from parse_args
        rc = exc.code
    err = capsys.readouterr().err
    assert rc == 2
    assert message in err and err.count("\n") == 1, err


def test_floor_table_lookup(tmp_path):
    """evaluate.py's ratio: the floor of a command in the table, None off the table or for an infeasible cell."""
    import json

    from hopnewton.eval.metrics import power_floor

    table = {"cells": [{"vx_cmd_m_s": 1.5, "z_m": 0.5, "floor_w": 0.8, "feasible": True}]}
    table["cells"].append({"vx_cmd_m_s": 2.0, "z_m": 0.5, "floor_w": 0.9, "feasible": False})
    path = tmp_path / "floor.json"
    path.write_text(json.dumps(table))
    assert power_floor(1.5, 0.5, path) == 0.8
    assert power_floor(1.5, 0.4, path) is None
    assert power_floor(2.0, 0.5, path) is None
    assert power_floor(None, 0.5, path) is None
    assert power_floor(1.5, 0.5, tmp_path / "missing.json") is None


def test_the_floor_table_reads_back_as_hop_solutions():
    """A cell of the floor table that evaluation reads (hopnewton.FLOOR_TABLE) as a HopSolution, its floor the table's;
    a command off the table is a one-line error."""
    import json

    from hopnewton import FLOOR_TABLE
    from hopnewton.eval.metrics import power_floor
    from hopnewton.tools.optimal.floor_table import floor_cell

    table = json.loads(FLOOR_TABLE.read_text())
    sol = floor_cell(table, 1.5, 0.4)
    assert (sol.vx_cmd_m_s, sol.z_m) == (1.5, 0.4) and sol.x.shape == (2 * sol.n_ctrl + 5,)
    assert sol.mean_power_w == power_floor(1.5, 0.4)
    with pytest.raises(ValueError, match=r"no cell \(1\.7 m/s, 0\.4 m\)"):
        floor_cell(table, 1.7, 0.4)


def _hop(vx, z, feasible, power, command=None):
    """A hop record as this script writes it (a floor table's ``details`` entry), with a dummy solution vector."""
    hop = {"vx_cmd_m_s": vx, "z_m": z, "n_ctrl": 4, "x": [0.1] * 13, "feasible": feasible, "mean_power_w": power}
    hop.update(period_s=0.04, max_scaled_residual=0.5 if feasible else 3.0, replay=[{"mean_power_w": power}])
    hop["replay"][0].update(max_scaled_residual=1.0, max_height_m=z, fell=False)
    return hop if command is None else {**hop, "command": command}


def test_nearest_periodic_hop_to_continue_from():
    """Periodic only; the same height before a nearer one; a slower speed before a faster; then the closest."""
    from hopnewton.tools.optimal.floor_table import nearest_periodic

    hops = [_hop(0.5, 0.5, True, 1.0), _hop(1.0, 0.5, False, 1.1), _hop(1.5, 0.5, True, 1.4)]
    hops += [_hop(1.0, 0.35, True, 0.8), _hop(0.0, 0.65, True, 2.2)]
    assert nearest_periodic(hops, 1.0, 0.5)["vx_cmd_m_s"] == 0.5  # not the failed 1.0, not the faster 1.5
    assert nearest_periodic(hops, 2.0, 0.5)["vx_cmd_m_s"] == 1.5
    assert nearest_periodic(hops, 0.0, 0.5)["vx_cmd_m_s"] == 0.5  # none slower: the closest faster one
    assert nearest_periodic(hops, 1.0, 0.6)["z_m"] == 0.65  # no hop at 0.6 m: the nearest height
    assert nearest_periodic([_hop(1.0, 0.5, False, 1.1)], 1.0, 0.5) is None


def test_continuation_speeds():
    from hopnewton.tools.optimal.floor_table import continuation, ramp_speeds

    assert continuation(0.5, 1.5, 0.25) == [0.75, 1.0, 1.25, 1.5]
    assert continuation(1.0, 1.5, 0.3) == [1.25, 1.5]  # equal steps of at most 0.3
    assert continuation(1.5, 1.5, 0.25) == [1.5]  # a re-solve from the cell's own hop
    assert ramp_speeds(1.0, 0.5) == [0.0, 0.5, 1.0]


def test_merge_keeps_unsolved_cells_and_the_better_hop():
    """Cells not re-solved stay (and get the old table's command); a periodic hop replaces a non-periodic one, a
    cheaper periodic hop a dearer one, but not the other way round; the result is in grid order."""
    from hopnewton.tools.optimal.floor_table import merge_cells

    old = {"command": "grid", "details": [_hop(0.0, 0.5, True, 0.9), _hop(1.0, 0.5, False, 1.1)]}
    old["details"] += [_hop(0.5, 0.35, True, 0.7)]
    new = [_hop(1.0, 0.5, True, 1.3, "cells"), _hop(0.5, 0.35, True, 0.75, "cells"), _hop(2.0, 0.65, False, 3.0, "c")]
    cells = merge_cells(old, new)
    got = [(c["vx_cmd_m_s"], c["z_m"], c["mean_power_w"], c["command"]) for c in cells]
    assert got == [(0.5, 0.35, 0.7, "grid"), (0.0, 0.5, 0.9, "grid"), (1.0, 0.5, 1.3, "cells"), (2.0, 0.65, 3.0, "c")]
    assert merge_cells(None, [_hop(1.0, 0.5, False, 1.0), _hop(1.0, 0.5, True, 2.0)])[0]["feasible"]
    # of two non-periodic hops the one nearer to periodic, whatever its power
    closer = {**_hop(1.0, 0.5, False, 2.0), "max_scaled_residual": 1.3}
    assert merge_cells(None, [_hop(1.0, 0.5, False, 1.0), closer])[0]["mean_power_w"] == 2.0
    assert merge_cells(None, [closer, _hop(1.0, 0.5, False, 1.0)])[0]["mean_power_w"] == 2.0


def test_solve_cells_continues_from_the_last_periodic_hop(tmp_path, monkeypatch):
    """--cells with the solver stubbed out: the continuation starts at the table's periodic hop, a failed stage is
    retried once through the midpoint, the next stage warm-starts from the last periodic hop (not the failure), every
    stage's JSON is written, and the floor table gets the new cell with its command, the other cells unchanged."""
    import json
    from types import SimpleNamespace

    from hopnewton.eval.metrics import power_floor
    from hopnewton.tools.optimal import optimal_hop as oh

    floor = tmp_path / "floor.json"
    table = oh.floor_table([_hop(0.5, 0.5, True, 1.0), _hop(1.0, 0.5, False, 1.2)], command="grid")
    floor.write_text(json.dumps(table))
    calls = []
    periodic = {0.75: [False, True], 0.625: [True], 1.0: [True], 1.25: [True]}  # 0.75 fails the first time

    def fake_run(vx, z, args, warm, fig_name=None, log=print):
        assert isinstance(warm.x, np.ndarray)  # warm_start reshapes it (a JSON list would not do)
        calls.append((vx, warm.vx_cmd_m_s))
        ok = periodic[vx].pop(0)
        sol = SimpleNamespace(vx_cmd_m_s=vx, x=np.zeros(13), n_ctrl=4)
        return {**_hop(vx, z, ok, 1.0 + vx / 10), "command": oh.command_line(args.argv)}, sol

    monkeypatch.setattr(oh, "run_command", fake_run)
    argv = ["--cells", "1:0.5", "--out", str(tmp_path / "out"), "--floor-json", str(floor)]
    args = oh.parse_args(argv)
    args.out.mkdir()
    oh.solve_cells(args, log=lambda *_: None)
    assert calls == [(0.75, 0.5), (0.625, 0.5), (0.75, 0.625), (1.0, 0.75)]
    names = sorted(p.name for p in args.out.glob("*.json"))
    assert names == ["hop_vx0.625_z0.5.json", "hop_vx0.75_z0.5.json", "hop_vx1_z0.5.json"]
    merged = json.loads(floor.read_text())
    cells = {(c["vx_cmd_m_s"], c["z_m"]): c for c in merged["cells"]}
    assert cells[(0.5, 0.5)]["command"] == "grid" and cells[(1.0, 0.5)]["feasible"]
    assert cells[(1.0, 0.5)]["command"] == "python scripts/optimal_hop.py " + " ".join(argv)
    assert merged["details"][1]["continuation"] == [0.75, 0.625, 0.75, 1.0]
    assert power_floor(1.0, 0.5, floor) == 1.1
    text = oh.floor_markdown(merged)
    assert text.startswith("1. `grid`\n") and "| 1 |" in text
    assert "2. `python scripts/optimal_hop.py --cells 1:0.5" in text and "| 2 (0.75, 0.625, 0.75, 1) |" in text
    # a second call continues from the table's new periodic hop (a JSON list there, as this script writes it)
    oh.solve_cells(oh.parse_args(["--cells", "1.25:0.5", "--out", str(args.out), "--floor-json", str(floor)]))
    assert calls[-1] == (1.25, 1.0)


def test_solve_cells_does_not_repeat_a_stage(tmp_path, monkeypatch):
    """Where the midpoint retry fails too, the failed stage would come next from the same hop again: the solve is
    deterministic, so it is skipped (docs/optimal_logs/cells_v6.log solved 1.60417 m/s twice from one hop)."""
    import json
    from types import SimpleNamespace

    from hopnewton.tools.optimal import optimal_hop as oh

    calls = []

    def fake_run(vx, z, args, warm, fig_name=None, log=print):
        calls.append((vx, warm.vx_cmd_m_s))
        sol = SimpleNamespace(vx_cmd_m_s=vx, x=np.zeros(13), n_ctrl=4)
        return _hop(vx, z, vx == 1.0, 1.0 + vx / 10), sol

    monkeypatch.setattr(oh, "run_command", fake_run)
    warm = tmp_path / "warm.json"
    warm.write_text(json.dumps(_hop(0.5, 0.5, True, 1.0)))
    args = oh.parse_args(["--cells", "1:0.5", "--warm", str(warm), "--out", str(tmp_path / "out")])
    args.out.mkdir()
    lines = []
    (record,) = oh.solve_cells(args, log=lines.append)
    assert calls == [(0.75, 0.5), (0.625, 0.5), (1.0, 0.5)]
    assert "  0.75 m/s from 0.5 m/s was solved above: not again" in lines
    assert record["vx_cmd_m_s"] == 1.0 and record["feasible"] and record["continuation"] == [0.75, 0.625, 1.0]


def test_a_bad_warm_file_is_one_line(tmp_path, capsys):
    from hopnewton.tools.optimal.optimal_hop import main

    bad = tmp_path / "notes.json"
    bad.write_text("{}")
    rc = main(["--cells", "1:0.5", "--warm", str(bad), "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert rc == 2 and "not a hop JSON or floor table" in err and err.count("\n") == 1, err


class _Array:
    def __init__(self, values):
        self.values = np.asarray(values, np.float32)

    def numpy(self):
        return self.values


class _ToyTape:
    """A stand-in for HopTape with the same evaluate/readout contract: loss = P(p) + sum_k w_k r_k^2 + w_tilt pen,
    the residuals r(p) = A p + b + 0.02 A sin(3 p) (nonlinear, full rank, zero at a point inside the bounds),
    P = mean p^2, pen = 0; float32 outputs."""

    def __init__(self, n_ctrl=4, seed=0):
        from hopnewton.tools.optimal.problem import RESIDUAL_SCALES, to_params

        rng = np.random.default_rng(seed)
        self.n_ctrl, self.n_params = n_ctrl, 2 * n_ctrl + 5
        self.period_s, self.vx_cmd_m_s, self.z0_m = 0.04, 1.0, 0.4
        self.a = rng.normal(size=(10, self.n_params)) * RESIDUAL_SCALES[:, None] * 3.0
        self.b = 0.0
        x_star = rng.uniform(0.3, 0.7, size=self.n_params)  # a periodic hop inside the bounds
        self.b = -self.r_of(to_params(x_star, n_ctrl))
        self.calls = 0

    def r_of(self, p):
        return self.a @ p + self.b + 0.02 * self.a @ np.sin(3.0 * p)

    def jac_si(self, p):
        return self.a + 0.06 * self.a * np.cos(3.0 * p)[None, :]

    def evaluate(self, params, weights):
        self.calls += 1
        p = np.asarray(params, np.float64)
        r = self.r_of(p)
        w = np.asarray(weights, np.float64)[:10]
        self.residual, self.penalty = _Array(r), _Array([0.0])
        self._power = float(np.mean(p**2))
        loss = self._power + float(w @ r**2)
        grad = 2.0 * p / len(p) + self.jac_si(p).T @ (2.0 * w * r)
        return np.float32(loss), grad.astype(np.float32).astype(np.float64)

    def readout(self):
        return {
            "energy_j": self._power * self.period_s,
            "residual": self.residual.numpy().astype(np.float64),
            "penalty": 0.0,
        }


def test_residual_jacobian_from_loss_gradients():
    """residual_jacobian's rows (a gradient at weight w_k = F / (2 scale_k r_k) less the power's gradient) are the
    Jacobian of the scaled residuals in optimizer units (the apex state's STATE_SCALES applied), to float32."""
    from hopnewton.tools.optimal.problem import RESIDUAL_SCALES, STATE_SCALES, residual_jacobian, to_params

    tape = _ToyTape()
    x = np.random.default_rng(1).uniform(0.2, 0.8, size=tape.n_params)
    r, jac, pen = residual_jacobian(tape, x)
    p = to_params(x, tape.n_ctrl)
    want = tape.jac_si(p) / RESIDUAL_SCALES[:, None]
    want[:, 2 * tape.n_ctrl :] *= STATE_SCALES
    assert tape.calls == 11 and pen == 0.0
    np.testing.assert_allclose(r, tape.r_of(p) / RESIDUAL_SCALES, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(jac, want, rtol=1e-3, atol=1e-3 * np.abs(want).max())


def test_restore_periodic_closes_a_hop_within_the_bounds():
    """From a start several units from periodic, the Levenberg-Marquardt restoration ends below its target, inside
    the bounds, with every step it takes lowering the residual; restore_steps=0 in solve() leaves the hop as the
    penalty stages left it, and the default restores it (history 'restore')."""
    from hopnewton.tools.optimal.problem import RESIDUAL_SCALES, SolveConfig, bounds, restore_periodic, solve, to_params

    tape = _ToyTape()
    x0 = np.full(tape.n_params, 0.5)
    start = np.max(np.abs(tape.r_of(to_params(x0, tape.n_ctrl)) / RESIDUAL_SCALES))
    assert start > 2.0
    x, evals, note = restore_periodic(tape, x0, 20, 0.5)
    lo, hi = np.array(bounds(tape.n_ctrl)).T
    assert np.all(x >= lo) and np.all(x <= hi)
    assert np.max(np.abs(tape.r_of(to_params(x, tape.n_ctrl)) / RESIDUAL_SCALES)) < 0.5, note
    assert "below 0.5" in note and evals == tape.calls

    cfg = SolveConfig(penalties=(1e-6,), max_iter=1, restore_steps=0)
    plain = solve(_ToyTape(), x0, cfg)
    assert np.max(np.abs(plain.scaled_residual())) > 1.0 and plain.history[-1]["mu"] == 1e-6
    cfg.restore_steps = 20
    fixed = solve(_ToyTape(), x0, cfg)
    assert fixed.history[-1]["mu"] == "restore" and np.max(np.abs(fixed.scaled_residual())) < 0.5
