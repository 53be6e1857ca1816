"""Recipe sweep behind ``scripts/sweep.py``: candidate recipes trained side by side, each evaluated on the command
grid and the headline, one ranked table.

A sweep is a TOML file::

    task = "hop_forward"                  # the task every candidate replaces or overrides
    [[candidate]]
    name = "c1"
    task_file = "candidates/c1.py"        # a whole tasks/<task>.py (relative to the spec), or leave it out
    overrides = ["env.reward.w_waste=1"]  # key=value overrides or flags (--from-scratch) of scripts/train.py

An optional top-level ``seeds = [0, 1]`` trains every candidate once per seed, as ``<name>_s<seed>`` (``--seed``),
in one shared tree, and adds a table that ranks the candidates over their seeds.

A candidate with a ``task_file`` trains in a copy of the project tree whose ``tasks/<task>.py`` is that file, so its
training command has no override and its run is exactly what ``python scripts/train.py --task <task>`` makes once the
file becomes the task's default (what ``tests/test_models.py`` asks of a committed model). Candidates with only
overrides train in the project tree itself.

Under ``--out DIR`` each candidate gets ``DIR/<name>/``: its run folder (``<task>/<date>_<name>/``), ``train.log``,
and ``eval_headline/`` and ``eval_grid/`` (scripts/evaluate.py's outputs). A candidate whose run has a checkpoint is
resumed with ``--resume`` (the same training, continued to its budget); one whose training is complete is not trained
again; an evaluation is redone only when the candidate's last checkpoint changed. ``DIR/ranking.md`` and
``ranking.json`` rank every candidate that has an evaluation: by grid cells meeting all targets, then by fewer falls
over the grid, then by headline power.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated

from tyro.conf import Positional, arg

from hopnewton import REPO_ROOT
from hopnewton.rl.checkpoints import iteration, latest
from hopnewton.tools.reproduce.plan import PAPER_HEADLINE
from hopnewton.tools.sweep_tables import rank, ranking_table, seeds_table, summarize_seeds
from hopnewton.util.cli import nargs

TREE_IGNORE = (".git", ".venv", "logs", "out", ".gpuwheels", ".gpujobs", "__pycache__", "*.egg-info", ".ruff_cache")


class SweepError(RuntimeError):
    """A user error: printed as one line, exit status 2."""


@dataclass
class Candidate:
    """One training of the sweep: a recipe (task file and/or overrides) with one seed. With ``seeds`` in the spec,
    each [[candidate]] becomes one of these per seed, named ``<name>_s<seed>``; ``group`` is the spec's name."""

    name: str
    task_file: Path | None = None
    overrides: list[str] = field(default_factory=list)
    seed: int = 0
    group: str = ""

    def __post_init__(self):
        self.group = self.group or self.name


@dataclass
class Sweep:
    task: str
    candidates: list[Candidate]
    path: Path
    seeds: tuple[int, ...] = (0,)


def load_sweep(path: Path) -> Sweep:
    """Read and check a sweep spec (SweepError on anything wrong, before any training starts)."""
    try:
        spec = tomllib.loads(Path(path).read_text())
    except FileNotFoundError:
        raise SweepError(f"sweep spec {path} does not exist") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise SweepError(
            f"cannot read sweep spec {path}: {exc.strerror if isinstance(exc, OSError) else exc}"
        ) from None
    except tomllib.TOMLDecodeError as exc:
        raise SweepError(f"sweep spec {path} is not valid TOML: {exc}") from None
    unknown = set(spec) - {"task", "candidate", "seeds"}
    if unknown:
        raise SweepError(f"sweep spec {path}: unknown key(s) {', '.join(sorted(unknown))} (task, seeds, candidate)")
    seeds = spec.get("seeds", [0])
    if (
        not isinstance(seeds, list)
        or not seeds
        or not all(isinstance(x, int) and not isinstance(x, bool) and 0 <= x < 2**31 for x in seeds)
        or len(set(seeds)) != len(seeds)
    ):
        raise SweepError(f"sweep spec {path}: seeds must be a list of distinct integers in [0, 2^31), got {seeds!r}")
    task = spec.get("task", "hop_forward")
    import tasks

    if task not in tasks.TASKS:
        raise SweepError(f"sweep spec {path}: unknown task '{task}'; available tasks: {', '.join(tasks.TASKS)}")
    raw = spec.get("candidate", [])
    if not raw:
        raise SweepError(f"sweep spec {path} has no [[candidate]]")
    out, seen = [], set()
    for i, c in enumerate(raw):
        extra = set(c) - {"name", "task_file", "overrides"}
        if extra:
            keys = ", ".join(sorted(extra))
            raise SweepError(f"candidate {i + 1}: unknown key(s) {keys} (name, task_file, overrides)")
        name = c.get("name", "")
        if not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9_.-]*", str(name)):
            raise SweepError(f"candidate {i + 1}: name {name!r} must be letters, digits, '_', '.', '-'")
        if name in seen:
            raise SweepError(f"candidate name {name!r} appears twice")
        seen.add(name)
        task_file = None
        if c.get("task_file"):
            task_file = (Path(path).parent / c["task_file"]).resolve()
            if not task_file.is_file():
                raise SweepError(f"candidate {name}: task_file {task_file} does not exist")
        overrides = list(c.get("overrides", []))
        if not all(isinstance(o, str) and ("=" in o or o.startswith("--")) for o in overrides):
            raise SweepError(f"candidate {name}: overrides must be strings key=value or scripts/train.py flags --name")
        if seeds == [0]:  # one seed: the run is named as the candidate (the folders of s2-s5)
            out.append(Candidate(name, task_file, overrides))
        else:
            out += [Candidate(f"{name}_s{k}", task_file, overrides, seed=k, group=name) for k in seeds]
    return Sweep(task, out, Path(path), tuple(seeds))


def check_candidate_config(sweep: Sweep, cand: Candidate, tree: Path) -> None:
    """Build the candidate's configs in its tree (a subprocess, so its tasks/ is the one imported): a task file that
    does not load or an override that does not apply is a SweepError before anything trains."""
    code = (
        "import sys; from hopnewton.apps.train import parse_args; from hopnewton.rl.train_args import build_configs\n"
        "build_configs(parse_args(sys.argv[1:]))\n"
    )
    argv = ["--task", sweep.task, "--device", "cpu", *cand.overrides]
    r = subprocess.run([sys.executable, "-c", code, *argv], cwd=tree, env=_env(tree), capture_output=True, text=True)
    if r.returncode != 0:
        lines = [ln for ln in (r.stderr or r.stdout).strip().splitlines() if ln.strip()]
        raise SweepError(f"candidate {cand.name}: its config does not build: {lines[-1] if lines else r.returncode}")


def _env(tree: Path, threads: int | None = None, commit: str | None = None) -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(tree), *filter(None, [env.get("PYTHONPATH")])])
    if threads:
        env["OMP_NUM_THREADS"] = str(threads)
    if commit:
        env["HOPNEWTON_COMMIT"] = commit
    return env


def prepare_tree(sweep: Sweep, cand: Candidate, out: Path, root: Path = REPO_ROOT) -> Path:
    """The directory the candidate trains in: a fresh copy of the project with its task file in place, or the
    project itself."""
    if cand.task_file is None:
        return root
    tree = out / "trees" / cand.group  # the seeds of one candidate share its tree
    if tree.exists():
        shutil.rmtree(tree)
    out_rel = _inside(out, root)
    ignore_top = {out_rel.parts[0]} if out_rel is not None and out_rel.parts else set()

    def ignore(directory, names):
        skip = set(shutil.ignore_patterns(*TREE_IGNORE)(directory, names))
        if Path(directory).resolve() == root.resolve():
            skip |= ignore_top & set(names)
        return skip

    shutil.copytree(root, tree, ignore=ignore, symlinks=True)
    shutil.copy(cand.task_file, tree / "tasks" / f"{sweep.task}.py")
    return tree


def _inside(path: Path, root: Path) -> Path | None:
    try:
        return Path(path).resolve().relative_to(root.resolve())
    except ValueError:
        return None


def last_checkpoint(cand_dir: Path, task: str) -> Path | None:
    """The candidate's latest checkpoint over its run folders (a resumed training writes a new folder per call)."""
    ckpts = [c for c in map(latest, cand_dir.glob(f"{task}/*/")) if c is not None]
    return max(ckpts, key=iteration, default=None)


def training_complete(ckpt: Path | None, target: int | None = None) -> bool:
    """The run of this checkpoint has done ``target`` iterations (None: its own budget, config.json's
    max_iterations), by its record.json."""
    if ckpt is None:
        return False
    record = ckpt.parent / "record.json"
    config = ckpt.parent / "config.json"
    if not record.is_file() or not config.is_file():
        return False
    rec = json.loads(record.read_text())
    goal = target or json.loads(config.read_text()).get("max_iterations")
    done = rec.get("start_iteration", 0) + rec.get("iterations", 0)
    return goal is not None and done >= goal and iteration(ckpt) + 1 >= goal


def train_command(sweep: Sweep, cand: Candidate, args, ckpt: Path | None) -> list[str]:
    cmd = [sys.executable, "scripts/train.py", "--task", sweep.task, "--log-root", str(args.out / cand.name)]
    cmd += ["--run-name", cand.name, "--no-final-eval"]
    if args.device:
        cmd += ["--device", args.device]
    if args.time_limit_s:
        cmd += ["--time-limit-s", f"{args.time_limit_s:g}"]
    if args.max_iterations:
        cmd += ["--max-iterations", str(args.max_iterations)]
    if args.num_envs:
        cmd += ["--num-envs", str(args.num_envs)]
    if cand.seed:
        cmd += ["--seed", str(cand.seed)]
    if ckpt is not None:
        cmd += ["--resume", str(ckpt)]
    return cmd + cand.overrides


def eval_commands(ckpt: Path, cand_dir: Path, args) -> dict[str, list[str]]:
    base = [sys.executable, "scripts/evaluate.py", "--checkpoint", str(ckpt), "--duration", f"{args.eval_duration:g}"]
    base += ["--overwrite", "--no-progress", "--device", args.eval_device or args.device or "cpu"]
    vx, z = PAPER_HEADLINE
    return {
        "headline": [*base, "--vx", f"{vx:g}", "--z", f"{z:g}", "--num-envs", "16", "--no-figures"]
        + ["--out", str(cand_dir / "eval_headline")],
        "grid": [*base, "--grid", "--trials", str(args.grid_trials), "--out", str(cand_dir / "eval_grid")],
    }


def _needs_eval(ckpt: Path, cand_dir: Path) -> bool:
    stamp = cand_dir / "evaluated.json"
    return not stamp.is_file() or json.loads(stamp.read_text()).get("checkpoint") != _rel(ckpt, cand_dir)


def _rel(ckpt: Path, cand_dir: Path) -> str:
    """A checkpoint's path relative to its candidate's folder (a sweep folder can move: a GPU host's comes back)."""
    return str(Path(ckpt).resolve().relative_to(cand_dir.resolve()))


def run_jobs(jobs: list[tuple[str, list[str], Path, dict, Path]], parallel: int) -> dict[str, int]:
    """Run (label, command, cwd, env, log) jobs, at most ``parallel`` at once; their exit codes by label."""
    pending, running, codes = list(jobs), {}, {}
    while pending or running:
        while pending and len(running) < parallel:
            label, cmd, cwd, env, log = pending.pop(0)
            log.parent.mkdir(parents=True, exist_ok=True)
            fh = log.open("a")
            fh.write(f"$ {' '.join(cmd)}\n")
            fh.flush()
            running[label] = (subprocess.Popen(cmd, cwd=cwd, env=env, stdout=fh, stderr=subprocess.STDOUT), fh)
            print(f"[sweep] started {label}", flush=True)
        time.sleep(0.5)
        for label, (proc, fh) in list(running.items()):
            if proc.poll() is not None:
                fh.close()
                codes[label] = proc.returncode
                del running[label]
                print(f"[sweep] {label} ended (exit {proc.returncode})", flush=True)
    return codes


def _read(path: Path) -> dict | None:
    return json.loads(path.read_text()) if path.is_file() else None


def evaluation_summary(eval_dir: Path) -> dict | None:
    """What the ranking reads of one checkpoint's evaluation (``eval_dir``'s ``eval_grid/`` and ``eval_headline/``,
    as ``eval_commands`` writes them): the grid's cells met, falls and power range, the headline's means and falls;
    None while either is missing."""
    grid = _read(eval_dir / "eval_grid" / "metrics.json")
    head = _read(eval_dir / "eval_headline" / "metrics.json")
    if grid is None or head is None:
        return None
    cells = grid["grid_summary"]["cells"]
    g = head["summary"] if "summary" in head else head

    def mean(key):
        v = g.get(key)
        return v.get("mean") if isinstance(v, dict) else v

    return {
        "grid_cells_met": int(grid["grid_cells_met"]),
        "grid_cells": len(cells),
        "grid_falls": int(sum(c.get("falls", 0) for c in cells)),
        "grid_power_w": [min(c["mean_power_w"] for c in cells), max(c["mean_power_w"] for c in cells)],
        "headline_power_w": mean("mean_power_w"),
        "headline_vx": mean("vx_mean"),
        "headline_apex_error": mean("apex_height_error"),
        "headline_falls": int(sum(head["falls"]["per_env"])),
    }


def candidate_row(sweep: Sweep, cand: Candidate, out: Path) -> dict | None:
    """One row of the ranking: the candidate's evaluated checkpoint, its grid and headline results."""
    cand_dir = out / cand.name
    stamp = _read(cand_dir / "evaluated.json")
    results = evaluation_summary(cand_dir)
    if stamp is None or results is None:
        return None
    ckpt = cand_dir / stamp["checkpoint"]
    record = _read(ckpt.parent / "record.json") or {}
    return {
        "name": cand.name,
        "candidate": cand.group,
        "seed": cand.seed,
        "checkpoint": str(_inside(ckpt, REPO_ROOT) or ckpt),
        "iterations": iteration(ckpt) + 1,
        "env_steps": record.get("env_steps"),
        "train_wall_s": sum(p.get("wall_clock_s", 0.0) for p in record.get("parts", [record])),
        "device": record.get("device_name", record.get("device")),
        **results,
        "task_file": str(_inside(cand.task_file, REPO_ROOT) or cand.task_file) if cand.task_file else None,
        "overrides": cand.overrides,
        "command": record.get("command"),
    }


def write_wallclock(sweep: Sweep, out: Path) -> Path | None:
    """``OUT/training_wallclock.png``: each candidate's training metrics (power, speed and apex errors, falls, the
    curriculum's bound) against its training wall-clock, from the longest progress.csv of its run folders (a
    continued run's holds the earlier calls' rows too)."""
    from hopnewton.tools.reproduce.report import fig_wallclock
    from hopnewton.tools.reproduce.tables import read_progress

    progress = {}
    for c in sweep.candidates:
        runs = [read_progress(p) for p in sorted((out / c.name).glob(f"{sweep.task}/*/progress.csv"))]
        if runs:
            progress[c.name] = max(runs, key=len)
    if not any(progress.values()):
        return None
    path = out / "training_wallclock.png"
    fig_wallclock(progress, path, f"Sweep {sweep.path.name}: training episodes against wall-clock, side by side")
    return path


def run_sweep(args) -> list[dict]:
    sweep = load_sweep(args.spec)
    cands = [c for c in sweep.candidates if not args.only or c.name in args.only or c.group in args.only]
    missing = set(args.only or []) - {c.name for c in sweep.candidates} - {c.group for c in sweep.candidates}
    if missing:
        raise SweepError(f"--only names no candidate of {args.spec}: {', '.join(sorted(missing))}")
    try:
        args.out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise SweepError(f"--out {args.out}: cannot make the folder ({exc.strerror})") from None
    from hopnewton.util.host import git_commit

    commit = git_commit()  # the project's, not the tree copy's (which has no .git)
    trees = {}
    for c in cands if args.train or args.evaluate else ():  # re-ranking what is there needs no tree
        if c.group not in trees:  # one tree and one config check per recipe, not per seed
            trees[c.group] = prepare_tree(sweep, c, args.out)
            check_candidate_config(sweep, c, trees[c.group])
    if args.train:
        jobs = []
        for c in cands:
            ckpt = last_checkpoint(args.out / c.name, sweep.task)
            if training_complete(ckpt, args.max_iterations):
                print(f"[sweep] {c.name}: training complete ({ckpt.name})", flush=True)
                continue
            label_commit = f"{commit}+{_inside(c.task_file, REPO_ROOT) or c.task_file}" if c.task_file else commit
            env = _env(trees[c.group], args.threads, label_commit)
            cmd = train_command(sweep, c, args, ckpt)
            jobs.append((f"train {c.name}", cmd, trees[c.group], env, args.out / c.name / "train.log"))
        run_jobs(jobs, args.parallel)
    if args.evaluate:
        jobs, stamps = [], {}
        for c in cands:
            ckpt = last_checkpoint(args.out / c.name, sweep.task)
            if ckpt is None or not _needs_eval(ckpt, args.out / c.name):
                continue
            stamps[c.name] = ckpt
            for kind, cmd in eval_commands(ckpt, args.out / c.name, args).items():
                env = _env(trees[c.group], args.threads)
                jobs.append((f"eval {c.name} {kind}", cmd, trees[c.group], env, args.out / c.name / f"eval_{kind}.log"))
        codes = run_jobs(jobs, args.parallel)
        for name, ckpt in stamps.items():
            if all(codes.get(f"eval {name} {k}") == 0 for k in ("headline", "grid")):
                (args.out / name / "evaluated.json").write_text(json.dumps({"checkpoint": _rel(ckpt, args.out / name)}))
    rows = rank([r for c in sweep.candidates if (r := candidate_row(sweep, c, args.out)) is not None])
    write_wallclock(sweep, args.out)
    (args.out / "ranking.json").write_text(json.dumps(rows, indent=1))
    table = ranking_table(rows, f"Sweep {args.spec.name}")
    if len(sweep.seeds) > 1:
        table += "\n" + seeds_table(summarize_seeds(rows))
    (args.out / "ranking.md").write_text(table)
    if not args.keep_trees and (args.out / "trees").exists():
        shutil.rmtree(args.out / "trees")
    return rows


@dataclass
class SweepArgs:
    """Train candidate recipes side by side, evaluate each, rank them."""

    spec: Annotated[Positional[Path], arg(metavar="SPEC")]
    """The sweep's TOML file (task, seeds, [[candidate]] name, task_file, overrides)."""
    out: Path
    """Candidates' runs, evaluations, ranking."""
    device: str | None = None
    """Training device, cpu or cuda:K (default: train.py's, CUDA when available)."""
    eval_device: str | None = None
    """Evaluation device (default: --device, else cpu)."""
    only: Annotated[tuple[str, ...] | None, nargs(str, metavar="NAME")] = None
    """These candidates of the spec only (a name, or name_sK for one seed)."""
    parallel: int = 2
    """Jobs at once (2: one per core of a 2-core CPU)."""
    threads: int | None = 1
    """OMP_NUM_THREADS of each job."""
    time_limit_s: float | None = None
    """Each training stops (saves, exports) after this many seconds; resume later."""
    max_iterations: int | None = None
    """Every candidate's budget instead of its task's (a test run)."""
    num_envs: int | None = None
    """Every candidate's envs instead of its task's (a test run)."""
    grid_trials: int = 8
    """Envs per grid cell."""
    eval_duration: float = 10.0
    """Seconds per evaluation rollout."""
    train: bool = True
    """Train what is not trained yet; --no-train evaluates and ranks what is there."""
    evaluate: Annotated[bool, arg(name="eval")] = True
    """Evaluate what is trained; --no-eval trains only (and ranks what was evaluated)."""
    keep_trees: bool = False
    """Keep the candidates' tree copies under OUT/trees."""


def parse_args(argv: list[str] | None = None) -> SweepArgs:
    """The command line as ``SweepArgs`` (its fields are the flags, their docstrings the help)."""
    from hopnewton.util.cli import parse, usage_error

    args = parse(SweepArgs, argv)
    for name in ("parallel", "grid_trials"):
        if getattr(args, name) < 1:
            usage_error(f"--{name.replace('_', '-')} must be at least 1")
    if args.threads is not None and args.threads < 1:
        usage_error("--threads must be at least 1")
    args.out = args.out.resolve()
    return args


def main(argv: list[str] | None = None) -> int:
    from hopnewton.util.cli import run_cli

    def body():
        rows = run_sweep(parse_args(argv))
        for i, r in enumerate(rows, 1):
            print(
                f"[sweep] {i}. {r['name']}: {r['grid_cells_met']} of {r['grid_cells']} cells, "
                f"{r['grid_falls']} grid falls, headline {r['headline_power_w']:.2f} W at {r['headline_vx']:.2f} m/s, "
                f"{r['headline_falls']} falls"
            )

    return run_cli(body, (SweepError,))
