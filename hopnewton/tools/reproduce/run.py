"""The results section in one command: ``python scripts/reproduce.py`` (behind it: this module).

1. **Train** every task of ``tasks.TASKS`` side by side, one worker process each, on one device: each runs
   ``scripts/train.py --task TASK`` with the task's defaults and nothing else (``--quick``: 4 envs, 1 iteration
   on the CPU), so what it trains is what the README's command trains.
2. **Evaluate** each trained policy in its worker as soon as its training ends (``plan.evaluations``): the headline
   command, and for ``hop_forward`` the command grid, a command step, the speed sweep and the robustness set.
3. **Report**: compare the headline runs (with the hover baseline), plot the target metrics against
   wall-clock, and write ``RESULTS.md`` with its figures into ``--out`` (``hopnewton.tools.reproduce.report``).

Everything lands in ``--out`` (default ``out/reproduce/<time>``) plus ``reproduce.tar.gz`` there, one archive of
it all without the bulky trajectories. The repository itself (``docs/RESULTS.md``, ``docs/figures/results/``,
``models/<task>/``) changes only with ``--update-repo``, and ``--quick`` refuses that flag.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tarfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

from tyro.conf import Suppress, arg

from hopnewton import MODELS_DIR, REPO_ROOT
from hopnewton.eval.settings import EvalArgs
from hopnewton.rl.checkpoints import final_checkpoint, latest
from hopnewton.tools.reproduce.plan import FULL, QUICK, Size, eval_args, evaluations
from hopnewton.util.cli import nargs, parse


class ReproduceError(RuntimeError):
    """A user error or a failed stage: printed as one line, exit status 2."""


# ------------------------------------------------------------------------------------------------ worker


def worker(task: str, out: Path, device: str, size: Size, seed: int, time_limit_s: float | None) -> None:
    """Train ``task`` with its defaults, then run its evaluations; state in ``out/tasks/<task>/status.json``.
    What an earlier worker finished there (the training, evaluations that succeeded) is kept, not redone."""
    from hopnewton.tools.reproduce.tables import read_json

    task_dir = out / "tasks" / task
    task_dir.mkdir(parents=True, exist_ok=True)
    status = read_json(task_dir / "status.json") or {"task": task, "stage": "train", "evaluations": {}}
    if status["stage"] != "train":
        print(f"[reproduce] {task}: trained earlier in {status['run_dir']}", flush=True)
        run_dir = out / status["run_dir"]
    else:
        run_dir = None

    def save():
        (task_dir / "status.json").write_text(json.dumps(status, indent=2))

    save()
    if run_dir is None:
        run_dir = _train(task, out, device, size, seed, time_limit_s, status)
        save()
        if status["stage"] == "train":
            done, budget = status["iterations"]
            raise ReproduceError(
                f"{task}: the training stopped at its time limit after {done} of {budget} iterations; continue it "
                f"with --continue --out {out}"
            )
    checkpoint = final_checkpoint(run_dir)
    for name, fields in evaluations(task, size, checkpoint).items():
        if status["evaluations"].get(name, {}).get("rc") == 0:
            continue
        eval_out = task_dir / "eval" / name
        if eval_out.exists():
            shutil.rmtree(eval_out)  # a half-written evaluation of an earlier worker
        t0 = time.time()
        rc = _evaluate(eval_args(fields, device, eval_out))
        status["evaluations"][name] = {
            "rc": rc,
            "out": str(eval_out.relative_to(out)),
            "seconds": round(time.time() - t0, 1),
        }
        save()
    status["stage"] = "done"
    save()
    failed = [name for name, e in status["evaluations"].items() if e["rc"] != 0]
    if failed:
        raise ReproduceError(f"{task}: evaluation(s) {', '.join(failed)} failed (see {task_dir / 'log.txt'})")


def _evaluate(args: EvalArgs) -> int:
    """One evaluation as ``scripts/evaluate.py`` runs it (the same checks, outputs and printed lines); its exit
    status: 0, or 2 after a one-line error."""
    from hopnewton import quiet_warp
    from hopnewton.eval.evaluate import evaluate, report_lines
    from hopnewton.eval.settings import EvalError
    from hopnewton.physics.asset import AssetError
    from hopnewton.util.cli import run_cli
    from hopnewton.util.outputs import OutputError, check_output_dir

    def body():
        check_output_dir(args.out, args.overwrite)
        quiet_warp()
        print("\n".join(report_lines(evaluate(args), args.out)))

    return run_cli(body, (EvalError, AssetError, OutputError))


def _train(task: str, out: Path, device: str, size: Size, seed: int, time_limit_s: float | None, status: dict) -> Path:
    from hopnewton.apps.train import final_summary, parse_args
    from hopnewton.rl import train

    # Only what places the output (and, for --quick, the toy size): device, seed and every setting are the defaults,
    # so the run's record.json shows the README's command. A non-default device or seed is passed on as given.
    argv = ["--task", task, "--log-root", str(out / "logs"), *size.train_args]
    from hopnewton.rl.train_args import default_device

    if device != default_device():
        argv += ["--device", device]
    if seed != 0:
        argv += ["--seed", str(seed)]
    if time_limit_s is not None:
        argv += ["--time-limit-s", f"{time_limit_s:g}"]
    if status.get("run_dir"):  # an earlier call stopped at its time limit: this one continues that training
        argv += ["--resume", str(final_checkpoint(out / status["run_dir"]))]
    t0 = time.time()
    run_dir = train.train(parse_args(argv), final_eval=final_summary)  # as scripts/train.py runs it
    from hopnewton.tools.reproduce.tables import read_json

    record = read_json(run_dir / "record.json") or {}
    stopped = record.get("stopped_by_time_limit", False)
    # relative to ``out``, so that a run finished elsewhere (--continue, --report-only) still finds it
    status.update(run_dir=str(run_dir.relative_to(out)), stage="train" if stopped else "evaluate")
    status["iterations"] = [record.get("iterations"), record.get("max_iterations")]  # of the whole training
    status["train_s"] = round(status.get("train_s", 0.0) + time.time() - t0, 1)
    return run_dir


# -------------------------------------------------------------------------------------------- the pipeline


@dataclass
class ReproduceArgs:
    """Train every task side by side with its defaults, evaluate each, write RESULTS.md: ``scripts/reproduce.py``'s
    options."""

    out: Path | None = None
    """Output directory; None: a new out/reproduce/<time>/ (``parse_args`` names it)."""
    device: str | None = None
    """cpu or cuda:K; None: CUDA when available (--quick: cpu)."""
    tasks: Annotated[tuple[str, ...], nargs(str, metavar="TASK")] = ()
    """The tasks to train; (): every task of tasks.TASKS."""
    quick: bool = False
    """The same pipeline at toy size on the CPU (a smoke test)."""
    update_repo: bool = False
    """Also write docs/RESULTS.md, docs/figures/results/ and models/<task>/ of this checkout."""
    seed: int = 0
    """Seed of every training and evaluation."""
    time_limit_s: float | None = None
    """A guard passed to every training (not part of the recipe)."""
    report_only: bool = False
    """Redo the report from the finished workers in --out."""
    evaluate_models: bool = False
    """Train nothing: evaluate the committed models/<task>/ (each staged as its worker's finished training) and
    report them."""
    resume: Annotated[bool, arg(name="continue")] = False
    """Finish a run in --out: keep its finished trainings and successful evaluations, do what is missing (a training
    stopped by --time-limit-s continues from its last checkpoint; one that was killed starts again)."""
    argv: Suppress[tuple[str, ...]] = ()
    """The command line as given (reproduce.json)."""


def parse_args(argv: list[str] | None = None) -> ReproduceArgs:
    """The command line as ``ReproduceArgs`` (its fields are the flags, their docstrings the help), checked."""
    import tasks

    a = parse(ReproduceArgs, argv)
    a.tasks = tuple(a.tasks or tasks.TASKS)
    unknown = [t for t in a.tasks if t not in tasks.TASKS]
    if unknown:
        raise ReproduceError(f"unknown task(s) {', '.join(unknown)}; available: {', '.join(tasks.TASKS)}")
    if a.quick and a.update_repo:
        raise ReproduceError(
            "--quick results are toy-sized: they never replace the committed ones (drop --update-repo)"
        )
    if a.time_limit_s is not None and not (a.time_limit_s > 0 and a.time_limit_s < float("inf")):
        raise ReproduceError(f"--time-limit-s must be a positive finite number, got {a.time_limit_s}")
    if a.evaluate_models and a.report_only:
        raise ReproduceError("--evaluate-models evaluates, --report-only does not: give one of them")
    missing = [t for t in a.tasks if a.evaluate_models and latest(MODELS_DIR / t) is None]
    if missing:
        raise ReproduceError(f"--evaluate-models: no checkpoint in models/{missing[0]}/ (train it first)")
    if (a.report_only or a.resume) and a.out is None:
        raise ReproduceError(f"{'--report-only' if a.report_only else '--continue'} needs --out (the run's directory)")
    out = a.out or REPO_ROOT / "out" / "reproduce" / time.strftime("%Y-%m-%d_%H-%M-%S")
    if not (a.report_only or a.resume) and out.exists() and any(out.iterdir()):
        raise ReproduceError(f"{out} exists and is not empty: pick another --out (or --continue it)")
    if (a.report_only or a.resume) and not (out / "tasks").is_dir():
        raise ReproduceError(f"{out} holds no workers of a reproduce run (no tasks/ folder)")
    a.out, a.device = out, a.device or ("cpu" if a.quick else None)
    a.argv = tuple(sys.argv[1:] if argv is None else argv)
    return a


def stage_committed(task: str, out: Path) -> None:
    """``models/<task>/`` as the finished training of ``task``'s worker in ``out`` (``--evaluate-models``): a copy
    under ``out/logs/<task>/committed/`` and a status that sends the worker straight to its evaluations. A worker
    that has a status already (``--continue``) keeps it."""
    from hopnewton.tools.reproduce.tables import read_json

    status_path = out / "tasks" / task / "status.json"
    if status_path.is_file():
        return
    run_dir = out / "logs" / task / "committed"
    shutil.copytree(MODELS_DIR / task, run_dir)
    record = read_json(run_dir / "record.json") or {}
    status = {"task": task, "stage": "evaluate", "evaluations": {}, "run_dir": str(run_dir.relative_to(out))}
    status["iterations"] = [record.get("iterations"), record.get("max_iterations")]
    status["train_s"] = record.get("wall_clock_s")
    status_path.parent.mkdir(parents=True, exist_ok=True)
    status_path.write_text(json.dumps(status, indent=2))


def run_workers(args: ReproduceArgs, device: str) -> dict[str, int]:
    """One worker process per task, all at once; returns {task: exit status}."""
    procs = {}
    env = dict(os.environ)
    env.setdefault("OMP_NUM_THREADS", "1" if device == "cpu" else "2")
    env["PYTHONUNBUFFERED"] = "1"
    for task in args.tasks:
        (args.out / "tasks" / task).mkdir(parents=True, exist_ok=True)
        log = args.out / "tasks" / task / "log.txt"
        cmd = [sys.executable, "-m", "hopnewton.tools.reproduce.run", "--worker", task, "--out", str(args.out)]
        cmd += ["--device", device, "--seed", str(args.seed)] + (["--quick"] if args.quick else [])
        if args.time_limit_s is not None:
            cmd += ["--time-limit-s", f"{args.time_limit_s:g}"]
        procs[task] = subprocess.Popen(cmd, stdout=log.open("w"), stderr=subprocess.STDOUT, env=env, cwd=REPO_ROOT)
        print(f"[reproduce] {task}: worker started, log {log}", flush=True)
    codes = {}
    for task, proc in procs.items():
        codes[task] = proc.wait()
        print(f"[reproduce] {task}: worker exited with {codes[task]}", flush=True)
    return codes


def archive(out: Path) -> Path:
    """``out/reproduce.tar.gz``: everything in ``out`` but the trajectories, TensorBoard events and intermediate
    checkpoints."""
    path = out / "reproduce.tar.gz"
    finals = {c for c in map(latest, (out / "logs").glob("*/*")) if c is not None}

    def keep(info: tarfile.TarInfo) -> tarfile.TarInfo | None:
        p = Path(info.name)
        if p.name == "trajectory.npz" or p.name == path.name or p.parent.name == "git":
            return None
        if p.name.startswith("events.out.tfevents"):  # TensorBoard's copy of progress.csv, stays in OUT/logs
            return None
        if p.suffix == ".pt" and p.name.startswith("model_") and out.parent / p not in finals:
            return None
        return info

    with tarfile.open(path, "w:gz") as tar:
        tar.add(out, arcname=out.name, filter=keep)
    return path


def reproduce(args: ReproduceArgs) -> Path:
    from hopnewton.rl.train_args import default_device
    from hopnewton.tools.reproduce import report
    from hopnewton.tools.reproduce.tables import read_json

    t0 = time.time()
    if not args.report_only:
        device = args.device or default_device()
        try:
            args.out.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise ReproduceError(f"cannot make {args.out}: {exc.strerror or exc}") from None
        if args.evaluate_models:
            for task in args.tasks:
                stage_committed(task, args.out)
        print(f"[reproduce] {len(args.tasks)} tasks side by side on {device} -> {args.out}", flush=True)
        codes = run_workers(args, device)
        earlier = read_json(args.out / "reproduce.json") or {}
        runs = [*earlier.get("runs", []), {"argv": args.argv, "wall_clock_s": round(time.time() - t0, 1)}]
        record = {"device": device, "quick": args.quick, "runs": runs, "evaluate_models": args.evaluate_models}
        record["wall_clock_s"] = round(sum(r["wall_clock_s"] for r in runs), 1)
        (args.out / "reproduce.json").write_text(json.dumps(record, indent=2))
        failed = [t for t, c in codes.items() if c != 0]
        if failed:
            report.write_report(args.out, args.tasks)  # for a look at what did finish; the repo is left alone
            raise ReproduceError(
                f"worker(s) {', '.join(failed)} failed (see {args.out}/tasks/<task>/log.txt); "
                f"finish with --continue --out {args.out}"
            )
    results = report.write_report(args.out, args.tasks)
    if args.update_repo:
        report.update_repo(args.out, args.tasks)
        print(f"[reproduce] wrote docs/RESULTS.md, docs/figures/results/ and models/ from {args.out}", flush=True)
    path = archive(args.out)
    print(f"[reproduce] {results} and {path} ({path.stat().st_size / 2**20:.1f} MiB)", flush=True)
    print(f"[reproduce] done in {time.time() - t0:.0f} s", flush=True)
    return path


@dataclass
class WorkerArgs:
    """One worker of a reproduce run (``run_workers`` starts it): train one task, then evaluate it."""

    worker: str
    """The task."""
    out: Path
    """The reproduce run's directory."""
    device: str
    """cpu or cuda:K."""
    seed: int = 0
    """Seed of the training and the evaluations."""
    quick: bool = False
    """Toy sizes (QUICK) instead of the task's (FULL)."""
    time_limit_s: float | None = None
    """A guard passed to the training."""


def _worker_main(argv: list[str]) -> int:
    a = parse(WorkerArgs, argv)
    from hopnewton import quiet_warp

    quiet_warp()
    worker(a.worker, a.out, a.device, QUICK if a.quick else FULL, a.seed, a.time_limit_s)
    return 0


def main(argv: list[str] | None = None) -> int:
    from hopnewton.eval.settings import EvalError
    from hopnewton.physics.asset import AssetError
    from hopnewton.rl.checkpoints import TrainError
    from hopnewton.util.cli import run_cli

    argv = sys.argv[1:] if argv is None else argv
    if "--worker" in argv:
        return run_cli(lambda: _worker_main(argv), (ReproduceError, TrainError, EvalError, AssetError))
    from hopnewton.tools.reproduce.report import ReportError

    return run_cli(lambda: reproduce(parse_args(argv)), (ReproduceError, ReportError, TrainError, EvalError))


if __name__ == "__main__":
    sys.exit(main())
