"""scripts/reproduce.py --quick: the whole results pipeline (train every task side by side, evaluate, report)."""

import json
import tarfile

import pytest

import tasks
from hopnewton.tools.reproduce.run import main, parse_args


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("reproduce") / "run"
    assert main(["--quick", "--out", str(out)]) == 0
    return out


def test_quick_trains_and_evaluates_every_task(quick_run):
    for task in tasks.TASKS:
        status = json.loads((quick_run / "tasks" / task / "status.json").read_text())
        assert status["stage"] == "done", task
        assert all(e["rc"] == 0 for e in status["evaluations"].values()), (task, status["evaluations"])
        record = json.loads((quick_run / "models" / task / "record.json").read_text())
        assert record["command"].startswith(f"python scripts/train.py --task {task} ")
        assert record["device"] == "cpu" and record["iterations"] == 1
    fwd = json.loads((quick_run / "tasks" / "hop_forward" / "status.json").read_text())["evaluations"]
    assert {"headline", "grid", "step", "sweep", "hover"} <= fwd.keys()


def test_quick_writes_results_page_figures_and_one_archive(quick_run):
    page = (quick_run / "RESULTS.md").read_text()
    assert "(--quick: toy sizes, not results)" in page
    for section in ("## Training", "## Headline", "## The command grid", "## Ablations", "## Against the targets"):
        assert section in page, section
    figures = quick_run / "figures" / "results"
    for name in ("training_wallclock.png", "grid.png", "step.png", "power_comparison.png", "kinematics.png"):
        assert (figures / name).stat().st_size > 10_000, name
    with tarfile.open(quick_run / "reproduce.tar.gz") as tar:
        names = tar.getnames()
    assert f"{quick_run.name}/RESULTS.md" in names
    assert not [n for n in names if n.endswith("trajectory.npz")]


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--quick", "--update-repo"], "never replace"),
        (["--tasks", "hop_sideways"], "unknown task"),
        (["--time-limit-s", "nan"], "positive finite"),
        (["--report-only"], "needs --out"),
        (["--evaluate-models", "--report-only", "--out", "x"], "give one of them"),
    ],
)
def test_bad_input_is_one_line(argv, message, capsys, tmp_path):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1


def test_evaluate_models_stages_each_committed_model_as_a_finished_training(tmp_path):
    from hopnewton import MODELS_DIR
    from hopnewton.rl.checkpoints import final_checkpoint, latest
    from hopnewton.tools.reproduce.run import stage_committed
    from hopnewton.tools.reproduce.tables import Run

    stage_committed("hop_forward", tmp_path)
    run = Run(tmp_path, "hop_forward")
    record = json.loads((MODELS_DIR / "hop_forward" / "record.json").read_text())
    # the worker skips the training and evaluates the committed checkpoint; the report reads the model's own record
    assert run.status["stage"] == "evaluate" and run.status["evaluations"] == {}
    assert final_checkpoint(run.run_dir).name == latest(MODELS_DIR / "hop_forward").name
    assert run.record == record and run.status["iterations"] == [record["iterations"], record["max_iterations"]]
    # --continue: a worker's status (here one that has evaluated) is kept, not staged again
    run.status["evaluations"] = {"headline": {"rc": 0}}
    (tmp_path / "tasks" / "hop_forward" / "status.json").write_text(json.dumps(run.status))
    stage_committed("hop_forward", tmp_path)
    assert Run(tmp_path, "hop_forward").status["evaluations"] == {"headline": {"rc": 0}}


def test_existing_output_is_refused(tmp_path):
    (tmp_path / "keep.txt").write_text("mine")
    assert main(["--quick", "--out", str(tmp_path)]) == 2
    assert (tmp_path / "keep.txt").read_text() == "mine"


@pytest.mark.parametrize("size", ["FULL", "QUICK"])
@pytest.mark.parametrize("task", tasks.TASKS)
def test_the_printed_evaluate_command_runs_what_the_worker_runs(task, size, tmp_path):
    """The worker evaluates EvalArgs (plan.eval_args); RESULTS.md prints them as a scripts/evaluate.py command
    (plan.flags): that command's parse is the same EvalArgs, field for field and type for type."""
    from dataclasses import fields

    from hopnewton.apps.evaluate import parse_args as evaluate_args
    from hopnewton.tools.reproduce import plan

    runs = plan.evaluations(task, getattr(plan, size), tmp_path / "model_3.pt")
    assert "headline" in runs
    for name, spec in runs.items():
        ran = plan.eval_args(spec, "cpu", tmp_path / name)
        printed = evaluate_args([*plan.flags(spec), "--device", "cpu", "--out", str(tmp_path / name)])
        assert printed == ran, name
        types = [(type(getattr(printed, f.name)), type(getattr(ran, f.name))) for f in fields(ran)]
        assert all(a is b for a, b in types), name


def test_quick_defaults_to_cpu(tmp_path):
    assert parse_args(["--quick", "--out", str(tmp_path / "new")]).device == "cpu"


def test_update_repo_refuses_an_incomplete_run(quick_run, tmp_path):
    """--update-repo replaces committed models only from a run where every task finished; nothing is touched else."""
    import shutil

    from hopnewton.tools.reproduce.report import ReportError, update_repo

    out = tmp_path / "run"
    shutil.copytree(quick_run, out)
    shutil.rmtree(out / "models" / "hop_forward_naive")
    repo = tmp_path / "repo"
    (repo / "models" / "hop_forward_naive").mkdir(parents=True)
    (repo / "models" / "hop_forward_naive" / "model_1.pt").write_text("committed")
    with pytest.raises(ReportError, match="hop_forward_naive is not finished"):
        update_repo(out, tasks.TASKS, repo=repo)
    assert (repo / "models" / "hop_forward_naive" / "model_1.pt").read_text() == "committed"


def test_a_training_stopped_by_its_time_limit_is_continued_not_restarted(tmp_path):
    """One training over two calls (a GPU call is at most 10 minutes): the first stops at its time limit and does
    not evaluate; --continue resumes its last checkpoint to the budget, and the record is of the whole training."""
    import dataclasses

    from hopnewton.tools.reproduce.plan import QUICK
    from hopnewton.tools.reproduce.run import ReproduceError, worker
    from hopnewton.tools.reproduce.tables import read_json

    size = dataclasses.replace(QUICK, train_args=("--num-envs", "4", "--max-iterations", "3", "--from-scratch"))
    out = tmp_path / "run"
    with pytest.raises(ReproduceError, match="stopped at its time limit after 1 of 3 iterations"):
        worker("hop_in_place", out, "cpu", size, 0, time_limit_s=1e-6)
    status = read_json(out / "tasks" / "hop_in_place" / "status.json")
    assert status["stage"] == "train" and not status["evaluations"]
    worker("hop_in_place", out, "cpu", size, 0, time_limit_s=None)
    status = read_json(out / "tasks" / "hop_in_place" / "status.json")
    assert status["stage"] == "done" and status["evaluations"]["headline"]["rc"] == 0
    record = read_json(out / status["run_dir"] / "record.json")
    assert record["iterations"] == 3 and [p["iterations"] for p in record["parts"]] == [1, 2]
    assert "--resume" not in record["command"] and "--resume" in record["parts"][1]["command"]
    assert len(list((out / "logs" / "hop_in_place").iterdir())) == 2  # one folder per call, no restart
