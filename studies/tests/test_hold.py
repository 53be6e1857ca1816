"""``python -m studies.optimal.hold``: its one-line errors, its options reaching the fixed-point solve and the planned
hops, and one run that writes the record and the figure (the fixed-point solve stubbed out)."""

import json
from dataclasses import replace

import numpy as np
import pytest

from studies.tests.toys import toy_hop


def _hop_json(tmp_path):
    """The toy hop as a hop JSON of scripts/optimal_hop.py."""
    path = tmp_path / "hop.json"
    path.write_text(json.dumps(toy_hop().to_json()))
    return path


@pytest.mark.parametrize(
    "argv, message",
    [
        (["hop.json", "--hops", "0"], "--hops must be in [1, 100], got 0"),
        (["hop.json", "--hops", "two"], "invalid int value"),
        (["hop.json", "--plan"], "--plan, --fp-descent, --fp-phase, --apex-time and --roll-gains need --fixed-point"),
        (["hop.json", "--apex-time"], "--apex-time and --roll-gains need --fixed-point"),
        (["hop.json", "--roll-gains", "0.1", "0.0", "0.3"], "need --fixed-point"),
        (["hop.json", "--fixed-point", "--fp-phase", "1"], "the arrival phase must be in [0, 1)"),
        (["hop.json", "--fixed-point", "--fp-descent", "nan"], "the descent start must be finite"),
        (["hop.json", "--fixed-point", "--roll-gains", "0.1", "0.2"], "expected 3 arguments"),
        (["/nonexistent/hop.json"], "/nonexistent/hop.json not found"),
        (["pyproject.toml", "--policy", "/nonexistent/model.pt"], "--policy /nonexistent/model.pt not found"),
        ([], "the following arguments are required: hop"),
    ],
)
def test_bad_input_is_one_line(argv, message, capsys):
    from studies.optimal.hold import main

    try:
        rc = main(argv)
    except SystemExit as exc:  # argparse's own errors exit from parse_args
        rc = exc.code
    err = capsys.readouterr().err
    assert rc == 2
    assert message in err and err.count("\n") == 1, err


def test_a_file_that_is_no_hop_is_one_line(tmp_path, capsys):
    from studies.optimal.hold import main

    bad = tmp_path / "notes.json"
    bad.write_text("{}")
    rc = main([str(bad), "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert rc == 2 and f"HOP {bad}: not a hop JSON of this script" in err and err.count("\n") == 1, err


def _fake_fixed_point(calls):
    """A stand-in for ``fixed_point.fixed_point_model`` on the toy hop (its apex and inputs as the fixed point's, no
    phase rule, no gain) that records what it was asked."""

    def fake(solution, gains, cfg, device, log, start):
        from hopnewton.tools.optimal.apex_hops import ApexHopper
        from hopnewton.tools.optimal.replay import apex_state
        from studies.optimal.closed_loop import FP_INPUTS, base_model

        calls.append({"gains": gains, "cfg": cfg, "start": start})
        model = base_model(solution, gains, ApexHopper(device))
        model.v_star, model.omega0 = np.zeros(len(FP_INPUTS)), apex_state(solution)[2]
        model.gain = np.zeros((len(FP_INPUTS), 4))
        model.arrival = {"ds": [0.0] * 4, "dv": [0.0] * len(FP_INPUTS), "v_star": 0.0}
        return model, {"fixed_point": {"worst_periodic_units": 0.0, "power_w": 1.0}}

    return fake


def test_the_cli_plans_around_the_fixed_point_with_the_headline_settings(monkeypatch, tmp_path):
    """``--fixed-point --plan`` and the headline's options reach the fixed-point solve (descent start, phase,
    apex_time) and the planned hops (the roll loop) as ``shooting.HEADLINE_RUN``; one planned hop of the toy hop runs
    (its traces and the fixed point's report in the record); plain --fixed-point keeps FP_GAINS, the default config and
    start, and the LQR."""
    from studies.optimal import fixed_point, shooting
    from studies.optimal.fixed_point import FP_GAINS, FP_UNKNOWNS, FixedPointConfig
    from studies.optimal.hold import closed_loop_check, fixed_point_run, parse_args

    calls = []
    monkeypatch.setattr(fixed_point, "fixed_point_model", _fake_fixed_point(calls))
    hop = _hop_json(tmp_path)
    argv = [str(hop), "--hops", "1", "--fixed-point", "--fp-descent", "1", "--fp-phase", "0.87", "--apex-time"]
    args = parse_args(argv + ["--roll-gains", "0.15", "0.02", "0.3", "--plan"])
    assert fixed_point_run(args) == shooting.HEADLINE_RUN
    out = closed_loop_check(toy_hop(), args, log=lambda *a: None)
    call = calls[-1]
    assert call["gains"] == replace(FP_GAINS, apex_time=True) and call["cfg"] == FixedPointConfig(phase=0.87)
    assert call["start"][FP_UNKNOWNS.index("descent")] == 1.0 and np.count_nonzero(call["start"]) == 1
    s = out["summary"]
    assert s["hops_run"] == 1 and "plan" in s["per_hop"][0] and s["fixed_point"]["fixed_point"]["power_w"] == 1.0
    assert (s["gains"]["roll"], s["gains"]["roll_rate"], s["gains"]["roll_lean"]) == (0.15, 0.02, 0.3)
    assert len(out["t_s"]) == len(out["contact"]) > 0

    lqr = []
    monkeypatch.setattr(shooting, "closed_loop", lambda *a: lqr.append(a) or {"summary": {}})
    plain = parse_args([str(hop), "--hops", "3", "--fixed-point"])
    assert fixed_point_run(plain) == shooting.FixedPointRun()
    shooting.fixed_point_closed_loop(toy_hop(), 3, fixed_point_run(plain))
    assert calls[-1]["gains"] == FP_GAINS and calls[-1]["cfg"] == FixedPointConfig() and calls[-1]["start"] is None
    assert lqr[0][1:3] == (3, FP_GAINS)


def test_one_run_writes_the_record_and_the_figure(monkeypatch, tmp_path, capsys):
    """The CLI on the toy hop's JSON, one hop around a (stubbed) fixed point under the LQR: the record names the hop
    and the command and has that hop; the figure is drawn; the replay's energy split is printed."""
    from studies.optimal import fixed_point
    from studies.optimal.hold import main

    monkeypatch.setattr(fixed_point, "fixed_point_model", _fake_fixed_point([]))
    hop, out = _hop_json(tmp_path), tmp_path / "out"
    argv = [str(hop), "--hops", "1", "--fixed-point", "--out", str(out)]
    assert main(argv) == 0
    record = json.loads((out / "closed_loop_vx0_z0.25.json").read_text())
    assert record["hop"] == str(hop) and record["command"] == "python -m studies.optimal.hold " + " ".join(argv)
    assert record["hops"] == 1 and record["hops_run"] == 1 and len(record["per_hop"]) == 1
    assert record["fixed_point"]["fixed_point"]["power_w"] == 1.0
    assert (out / "optimal_hop_vx0_z0.25.png").stat().st_size > 0
    printed = capsys.readouterr().out
    assert "closed loop in MuJoCo, 1 of 1 hops" in printed and "of the energy in stance" in printed
