"""scripts/sweep.py: the spec's checks, the ranking, and one tiny sweep end to end (train, evaluate, rank, resume)."""

import json
import subprocess
import sys

import pytest

from hopnewton import REPO_ROOT
from hopnewton.tools.sweep import SweepError, load_sweep, parse_args, rank, run_sweep, training_complete

CANDIDATE = REPO_ROOT / "docs" / "runs" / "recipe_sweep" / "s2" / "candidates" / "r3_curfast.py"


def _spec(tmp_path, text: str):
    path = tmp_path / "sweep.toml"
    path.write_text(text)
    return path


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("task = [", "not valid TOML"),
        ('task = "hop_forward"\n', "has no [[candidate]]"),
        ('task = "hop_sideways"\n[[candidate]]\nname = "a"\n', "unknown task 'hop_sideways'"),
        ('tsk = "hop_forward"\n[[candidate]]\nname = "a"\n', "unknown key(s) tsk"),
        ('[[candidate]]\nname = "a"\n[[candidate]]\nname = "a"\n', "appears twice"),
        ('[[candidate]]\nname = "a b"\n', "must be letters"),
        ('[[candidate]]\nname = "a"\ntask_file = "nowhere.py"\n', "does not exist"),
        ('[[candidate]]\nname = "a"\noverrides = ["env.reward.w_waste"]\n', "key=value"),
        ('[[candidate]]\nname = "a"\nlr = 1\n', "unknown key(s) lr"),
    ],
)
def test_a_bad_spec_is_one_clear_error(tmp_path, text, message):
    with pytest.raises(SweepError) as exc:
        load_sweep(_spec(tmp_path, text))
    assert message in str(exc.value) and "\n" not in str(exc.value)


def test_bad_input_on_the_command_line_is_one_line(tmp_path):
    """One line on stderr, exit 2, nothing trained: a missing or unreadable spec, an --out that is a file, and an
    override that does not apply (checked in the candidate's tree before anything trains)."""
    spec = _spec(tmp_path, '[[candidate]]\nname = "a"\noverrides = ["env.reward.w_wastee=1"]\n')
    good = REPO_ROOT / "docs" / "runs" / "recipe_sweep" / "s2" / "sweep.toml"
    (tmp_path / "a_file").write_text("")
    for argv, message in (
        ([str(tmp_path / "none.toml")], "does not exist"),
        ([str(tmp_path)], "cannot read sweep spec"),  # a folder
        ([str(good), "--out", str(tmp_path / "a_file"), "--no-train"], "cannot make the folder"),
        ([str(spec)], "w_wastee"),
    ):
        r = subprocess.run(
            [sys.executable, "scripts/sweep.py", *argv, "--device", "cpu"]
            + ([] if "--out" in argv else ["--out", str(tmp_path / "out")]),
            cwd=REPO_ROOT,
            capture_output=True,
            text=True,
        )
        assert r.returncode == 2, r.stderr
        assert r.stderr.startswith("error: ") and len(r.stderr.strip().splitlines()) == 1, r.stderr
        assert message in r.stderr, r.stderr
    assert not list((tmp_path / "out").glob("a/*"))


def test_rank_orders_by_cells_then_grid_falls_then_headline_power():
    rows = [
        {"name": "slow", "grid_cells_met": 7, "grid_falls": 0, "headline_power_w": 3.0},
        {"name": "best", "grid_cells_met": 9, "grid_falls": 4, "headline_power_w": 5.0},
        {"name": "cheap", "grid_cells_met": 7, "grid_falls": 0, "headline_power_w": 2.0},
        {"name": "falls", "grid_cells_met": 7, "grid_falls": 3, "headline_power_w": 1.0},
    ]
    assert [r["name"] for r in rank(rows)] == ["best", "cheap", "slow", "falls"]


def test_a_tiny_sweep_trains_evaluates_ranks_and_resumes(tmp_path, capsys):
    """One task-file candidate: it trains in a tree whose tasks/hop_forward.py is its file (so its command has no
    override), is evaluated on the headline and the grid, and is ranked; run again with a larger budget it continues
    its run (--resume) and is evaluated again, on the new checkpoint only."""
    spec = _spec(tmp_path, f'task = "hop_forward"\n[[candidate]]\nname = "r3"\ntask_file = "{CANDIDATE}"\n')
    out = tmp_path / "out"
    argv = [str(spec), "--out", str(out), "--device", "cpu", "--num-envs", "2", "--grid-trials", "1"]
    argv += ["--eval-duration", "0.3", "--parallel", "2", "--keep-trees"]
    rows = run_sweep(parse_args([*argv, "--max-iterations", "1"]))
    assert (out / "trees" / "r3" / "tasks" / "hop_forward.py").read_text() == CANDIDATE.read_text()
    (row,) = rows
    assert row["name"] == "r3" and row["iterations"] == 1 and row["grid_cells"] == 15
    assert "=" not in row["command"].split("--task hop_forward", 1)[1]  # no key=value override
    assert row["task_file"] == str(CANDIDATE.relative_to(REPO_ROOT))
    table = (out / "ranking.md").read_text()
    assert "| 1 | r3 | 1 |" in table and row["command"] in table
    assert json.loads((out / "ranking.json").read_text()) == rows
    assert (out / "training_wallclock.png").stat().st_size > 0
    first = json.loads((out / "r3" / "evaluated.json").read_text())["checkpoint"]
    # the budget of the first call is done: a second call with the same budget trains nothing
    capsys.readouterr()
    run_sweep(parse_args([*argv, "--max-iterations", "1", "--no-eval"]))
    assert "[sweep] r3: training complete (model_0.pt)" in capsys.readouterr().out
    assert len(list(out.glob("r3/hop_forward/*/model_*.pt"))) == 1
    # a larger budget continues the same training and re-evaluates its new last checkpoint
    (row,) = run_sweep(parse_args([*argv, "--max-iterations", "2"]))
    assert row["iterations"] == 2
    assert json.loads((out / "r3" / "evaluated.json").read_text())["checkpoint"] != first
    record = json.loads(next(out.glob("r3/hop_forward/*/record.json")).read_text())
    assert "parts" in record


def test_training_complete_reads_the_record(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    ckpt = run / "model_9.pt"
    ckpt.write_bytes(b"")
    (run / "config.json").write_text(json.dumps({"max_iterations": 10}))
    assert not training_complete(ckpt)  # no record yet
    (run / "record.json").write_text(json.dumps({"start_iteration": 0, "iterations": 6}))
    assert not training_complete(ckpt)
    (run / "record.json").write_text(json.dumps({"start_iteration": 0, "iterations": 10}))
    assert training_complete(ckpt) and training_complete(ckpt, 10) and not training_complete(ckpt, 20)
    assert not training_complete(None)


def test_parse_args_rejects_nonsense(capsys):
    for bad in (["s.toml", "--out", "o", "--parallel", "0"], ["s.toml", "--out", "o", "--threads", "0"], ["s.toml"]):
        with pytest.raises(SystemExit) as exc:
            parse_args(bad)
        assert exc.value.code == 2
    assert capsys.readouterr().err.startswith("error: ")
