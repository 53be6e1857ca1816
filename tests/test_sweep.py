"""scripts/sweep.py: the spec's checks, the ranking, and one tiny sweep end to end (train, evaluate, rank, resume)."""

import json
import subprocess
import sys

import pytest

from hopnewton import REPO_ROOT
from hopnewton.tools.sweep import SweepError, load_sweep, parse_args, run_sweep, training_complete
from hopnewton.tools.sweep_tables import rank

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
        ('[[candidate]]\nname = "a"\noverrides = [1]\n', "key=value"),
        ('[[candidate]]\nname = "a"\nlr = 1\n', "unknown key(s) lr"),
        ('seeds = [0, 0]\n[[candidate]]\nname = "a"\n', "distinct integers"),
        ('seeds = [-1]\n[[candidate]]\nname = "a"\n', "distinct integers"),
        ('seeds = []\n[[candidate]]\nname = "a"\n', "distinct integers"),
        ('seeds = 3\n[[candidate]]\nname = "a"\n', "distinct integers"),
    ],
)
def test_a_bad_spec_is_one_clear_error(tmp_path, text, message):
    with pytest.raises(SweepError) as exc:
        load_sweep(_spec(tmp_path, text))
    assert message in str(exc.value) and "\n" not in str(exc.value)


def test_a_train_flag_is_an_override_and_a_bad_one_fails_before_training(tmp_path):
    """``--from-scratch`` (a flag of scripts/train.py, no ``=``) is an override; an unknown flag is refused by the
    config check that runs before anything trains."""
    from hopnewton.tools.sweep import check_candidate_config

    sweep = load_sweep(_spec(tmp_path, '[[candidate]]\nname = "a"\noverrides = ["--from-scratch"]\n'))
    assert sweep.candidates[0].overrides == ["--from-scratch"]
    check_candidate_config(sweep, sweep.candidates[0], REPO_ROOT)
    bad = load_sweep(_spec(tmp_path, '[[candidate]]\nname = "b"\noverrides = ["--from-scrach"]\n'))
    with pytest.raises(SweepError, match="candidate b: its config does not build"):
        check_candidate_config(bad, bad.candidates[0], REPO_ROOT)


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


def test_seeds_make_one_training_per_candidate_and_seed(tmp_path):
    """``seeds`` turns each candidate into one run per seed, named name_sK, whose command passes --seed K (none for
    seed 0, the default); without it a candidate is one run of seed 0 under its own name."""
    from hopnewton.tools.sweep import prepare_tree, train_command

    sweep = load_sweep(_spec(tmp_path, 'seeds = [0, 3]\n[[candidate]]\nname = "a"\noverrides = ["x=1"]\n'))
    assert [(c.name, c.group, c.seed, c.overrides) for c in sweep.candidates] == [
        ("a_s0", "a", 0, ["x=1"]),
        ("a_s3", "a", 3, ["x=1"]),
    ]
    args = parse_args([str(tmp_path / "sweep.toml"), "--out", str(tmp_path / "out")])
    s0, s3 = (train_command(sweep, c, args, None) for c in sweep.candidates)
    assert "--seed" not in s0 and s3[s3.index("--seed") + 1] == "3" and s3[-1] == "x=1"
    # the seeds of a task-file candidate train in one tree copy, named by the candidate
    root = tmp_path / "project"
    (root / "tasks").mkdir(parents=True)
    (root / "tasks" / "hop_forward.py").write_text("# the default\n")
    spec = _spec(tmp_path, f'seeds = [0, 1]\n[[candidate]]\nname = "b"\ntask_file = "{CANDIDATE}"\n')
    trees = {prepare_tree(load_sweep(spec), c, tmp_path / "out", root=root) for c in load_sweep(spec).candidates}
    assert trees == {tmp_path / "out" / "trees" / "b"}
    assert (tmp_path / "out" / "trees" / "b" / "tasks" / "hop_forward.py").read_text() == CANDIDATE.read_text()
    (one,) = load_sweep(_spec(tmp_path, '[[candidate]]\nname = "a"\n')).candidates
    assert (one.name, one.group, one.seed) == ("a", "a", 0)


def test_the_seed_summary_ranks_candidates_by_their_mean_cells():
    from hopnewton.tools.sweep_tables import seeds_table, summarize_seeds

    def row(cand, seed, cells, falls, power):
        return dict(name=f"{cand}_s{seed}", candidate=cand, seed=seed, grid_cells=15, grid_cells_met=cells,
                    grid_falls=falls, headline_power_w=power, headline_vx=1.4)  # fmt: skip

    rows = [row("a", 0, 8, 1, 2.0), row("a", 1, 13, 0, 2.4), row("b", 0, 12, 0, 3.0), row("b", 1, 8, 5, 3.2)]
    groups = summarize_seeds(rows)
    assert [g["candidate"] for g in groups] == ["a", "b"]  # 10.5 against 10 cells
    a = groups[0]
    assert a["seeds"] == [0, 1] and a["grid_cells_met_range"] == [8, 13] and a["grid_falls"] == 1
    assert a["grid_cells_met_mean"] == 10.5 and abs(a["headline_power_w_mean"] - 2.2) < 1e-12
    assert "| 1 | a | 0, 1 | 10.5 of 15 (8-13) | 1 | 2.20 | 1.40 |" in seeds_table(groups)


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
