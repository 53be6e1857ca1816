"""The benchmark's quick CPU path: every layer is measured, the report files are written, failures become rows
and exit status 1."""

import json

import numpy as np
import pytest

from hopnewton.tools.benchmark import MEASUREMENTS, main

QUICK = ["--device", "cpu", "--num-envs", "4", "--steps", "2", "--repeats", "1", "--warmup", "0"]
QUICK += ["--train-iterations", "1", "--mujoco-c-batch", "4"]


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench")
    argv = QUICK + ["--out", str(out), "--sweep-options", "--sweep-num-envs", "4", "--sweep-sets", "[{}]", "--profile"]
    assert main(argv) == 0
    return out, json.loads((out / "benchmark.json").read_text())


def test_every_layer_has_a_positive_throughput(report):
    _, results = report
    rows = {r["measurement"]: r for r in results["rows"]}
    assert set(rows) == set(MEASUREMENTS)
    for name, row in rows.items():
        assert row["error"] is None, f"{name}: {row['error']}"
        assert row["num_envs"] == 4
        assert row["env_steps_per_s"] > 0
    assert rows["env_step"]["vs_raw"] > 0
    assert rows["mjwarp_step"]["array_bytes"] > 0
    train = rows["train"]
    assert train["collect_s"] > 0 and train["update_s"] > 0
    assert 0 < train["update_fraction"] < 1
    assert train["steps"] == 24  # hop_forward's num_steps_per_env


def test_mujoco_c_sweep_profile_and_meta(report):
    _, results = report
    threads = [r["threads"] for r in results["mujoco_c"]]
    assert threads[0] == 1
    for r in results["mujoco_c"]:
        assert r["error"] is None and r["env_steps_per_s"] > 0 and r["finite"]
    for r in results["rows"]:
        assert r["x_mujoco_c_1core"] > 0
    (sweep,) = results["sweep"]
    assert sweep["error"] is None and sweep["env_steps_per_s"] > 0 and sweep["raw_env_steps_per_s"] > 0
    assert sweep["resolved_options"]["iterations"] > 0
    assert "CUDA" in results["profile"]["error"]  # skipped on the CPU, and says why
    versions = results["meta"]["versions"]
    for pkg in ("warp-lang", "newton", "mujoco", "mujoco-warp", "torch"):
        assert versions[pkg]


def test_markdown_and_plot_are_written(report):
    out, _ = report
    md = (out / "benchmark.md").read_text()
    for text in ("| N | measurement |", "mujoco_warp.step only", "MuJoCo C", "update share", "option sweep"):
        assert text in md
    png = (out / "throughput.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 1000


def test_a_failing_measurement_becomes_an_error_row(tmp_path, capsys):
    argv = QUICK + ["--out", str(tmp_path), "--skip", "train", "--solver-options", '{"cone": "no-such-cone"}']
    assert main(argv) == 1  # the run goes on, writes its report, and says it failed
    assert "measurement(s) failed" in capsys.readouterr().err
    results = json.loads((tmp_path / "benchmark.json").read_text())
    assert results["rows"] and all(r["error"] and "env build" in r["error"] for r in results["rows"])
    assert "train" not in {r["measurement"] for r in results["rows"]}
    assert results["mujoco_c"][0]["error"]
    assert "failed" in (tmp_path / "benchmark.md").read_text()
    assert (tmp_path / "throughput.png").exists()


def test_bad_options_are_a_usage_error(tmp_path, capsys):
    assert main(["--device", "cpu", "--out", str(tmp_path), "--solver-options", "{iterations: 1}"]) == 2
    assert "--solver-options is not valid JSON" in capsys.readouterr().err
    assert main(["--device", "cpu", "--out", str(tmp_path), "--num-envs", "0"]) == 2


def test_nested_layers_are_timed_together_and_checked_for_containment(tmp_path):
    """The five layers are timed interleaved (same stretch of the rollout), and the report checks each outer layer
    (e.g. HopEnv.step) against the layer it contains (e.g. mujoco_warp.step). Whether this machine's timings obey it
    is the benchmark's finding (its table flags "a timing artefact"), not a test's: at 16 envs x 4 steps on a shared
    CI core the captured env step once timed 4 % faster than the sim step it contains."""
    argv = ["--device", "cpu", "--num-envs", "16", "--steps", "4", "--repeats", "7", "--warmup", "1"]
    assert main([*argv, "--skip", "train", "mujoco-c", "--out", str(tmp_path)]) == 0
    results = json.loads((tmp_path / "benchmark.json").read_text())
    rows = {r["measurement"]: r for r in results["rows"]}
    assert all(rows[m]["interleaved"] and len(rows[m]["seconds"]) == 7 for m in rows)
    checks = results["containment"]
    pairs = {("env_step", "env_graph"), ("env_graph", "sim_step"), ("sim_step", "solver_step")}
    assert {(c["outer"], c["inner"]) for c in checks} == pairs | {("solver_step", "mjwarp_step")}
    for c in checks:  # each check is the median of its paired repeats' ratios, against their spread
        assert len(c["ratios"]) == 7 and c["ratio"] == pytest.approx(float(np.median(c["ratios"])))
        assert c["violated"] == (c["ratio"] > 1.0 + c["noise"])
    assert "## Nested layers" in (tmp_path / "benchmark.md").read_text()


@pytest.mark.parametrize(
    ("inner_s", "violated"),
    [
        ([1.0, 1.0, 1.0, 1.0, 1.0], False),  # the inner layer as fast as the outer one: within the 2 % floor
        ([0.5, 0.6, 0.5, 0.55, 0.5], False),  # the inner layer faster: as it should be
        ([1.2, 1.21, 1.19, 1.2, 1.2], True),  # the inner layer 20 % slower in every repeat: an artefact
        ([1.3, 0.7, 1.4, 0.6, 1.05], False),  # 5 % slower in the median, but the repeats spread by 30 %
    ],
)
def test_containment_flags_an_outer_layer_faster_beyond_the_noise(inner_s, violated):
    from hopnewton.tools.benchmark.report import containment

    outer = {"num_envs": 8, "measurement": "env_graph", "interleaved": True, "env_steps_per_s": 1.0}
    inner = {"num_envs": 8, "measurement": "sim_step", "interleaved": True, "env_steps_per_s": 1.0}
    rows = [{**outer, "seconds": [1.0] * 5}, {**inner, "seconds": inner_s}]
    (check,) = containment({"rows": rows})
    assert (check["outer"], check["inner"]) == ("env_graph", "sim_step")
    assert check["ratio"] == pytest.approx(float(np.median(inner_s))) and check["violated"] is violated


def test_the_report_names_the_commit_given_by_the_gpu_call(monkeypatch):
    """A GPU host's copy of the tree carries a stale .git: the commit comes from $HOPNEWTON_COMMIT, as in training."""
    from hopnewton.util.host import commit_state, git_commit

    monkeypatch.setenv("HOPNEWTON_COMMIT", "4234dcb")
    assert commit_state() == ("4234dcb", None)  # the benchmark's meta["git"]
    assert git_commit() == "4234dcb"  # training's record.json and the sweep
    monkeypatch.delenv("HOPNEWTON_COMMIT")
    assert commit_state()[0] not in (None, "4234dcb")
    assert git_commit().split("-")[0] == commit_state()[0]
