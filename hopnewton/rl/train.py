"""Training entry point behind ``scripts/train.py``: config, run directory, rsl-rl runner, export.

Run directory ``logs/<task>/<YYYY-mm-dd_HH-MM-SS>_<run>/``: TensorBoard events, ``config.json``,
``model_<it>.pt`` checkpoints, and at the end ``exported/policy.pt`` (TorchScript) and
``exported/policy.onnx``, both mapping the 18-D observation straight to throttles in [0, 1].

Multi-GPU: under ``torchrun --nproc_per_node=N`` each rank builds its env on ``cuda:LOCAL_RANK``
with seed ``seed + RANK``; rsl-rl averages gradients over NCCL and only rank 0 logs and saves.
"""

from __future__ import annotations

import copy
import json
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

from hopnewton import quiet_warp
from hopnewton.rl.checkpoints import TrainError, build_runner, check_checkpoint, load_checkpoint
from hopnewton.rl.resume import continuation, whole_record
from hopnewton.rl.train_args import (
    TrainArgs,
    build_configs,
    check_log_root,
    check_size,
    default_init,
    make_log_dir,
    max_iterations,
)
from hopnewton.util.cli import first_line
from hopnewton.util.config_tree import to_jsonable
from hopnewton.util.host import device_name, git_commit

if TYPE_CHECKING:
    from hopnewton.env.config import EnvConfig


def world_size() -> int:
    return int(os.environ.get("WORLD_SIZE", "1"))


def run_record(
    args: TrainArgs, env_cfg, ppo_cfg, iterations: int, wall_s: float, budget: int, start: int, stopped: bool
) -> dict:
    """What made a run: the command, seed, commit, device, wall-clock, env-steps, budget and library versions.
    ``iterations`` is how many this run did (of ``budget``, from iteration ``start``); ``stopped``: the time limit
    ended it early."""
    import importlib.metadata as md
    import shlex

    versions = {}
    for pkg in ("warp-lang", "newton", "mujoco-warp", "torch", "rsl-rl-lib"):
        try:
            versions[pkg] = md.version(pkg)
        except md.PackageNotFoundError:
            versions[pkg] = None
    return {
        "command": shlex.join(["python", "scripts/train.py", *args.argv]),
        "task": args.task,
        "seed": ppo_cfg["seed"],
        "commit": git_commit(),
        "device": env_cfg.device,
        "device_name": device_name(env_cfg.device),
        "num_envs": env_cfg.num_envs,
        "world_size": world_size(),
        "max_iterations": budget,
        "start_iteration": start,
        "iterations": iterations,
        "stopped_by_time_limit": stopped,
        "env_steps": iterations * env_cfg.num_envs * ppo_cfg["num_steps_per_env"] * world_size(),
        "wall_clock_s": round(wall_s, 1),
        "finished": time.strftime("%Y-%m-%d %H:%M:%S %Z"),
        "versions": versions,
    }


def cpu_threads(environ=os.environ, cpu_count=os.cpu_count, loadavg=os.getloadavg) -> int | None:
    """torch's thread count for a CPU training: None (torch's own choice) when OMP_NUM_THREADS is set, else the cores
    that the last minute's load leaves free, at least one. Two trainings started side by side then take one core
    each instead of both taking every core (issue 28 measured the README's command started beside other work, with
    torch's own thread count, at 114 env-steps/s on 2 cores, against 3,300 alone)."""
    if environ.get("OMP_NUM_THREADS"):
        return None
    cores = cpu_count() or 1
    try:
        busy = loadavg()[0]
    except OSError:
        busy = 0.0
    return max(1, min(cores, int(cores - busy + 0.5)))


def train(args: TrainArgs, final_eval: Callable[[Path, str, EnvConfig], object] | None = None) -> Path | None:
    """One training run. Everything that can be checked is checked before the run directory is made.

    ``final_eval(log_dir, task, env_cfg)``, when given and ``args.final_eval`` is on, looks at the saved and exported
    run last (the entry point passes :func:`hopnewton.apps.train.final_summary`); its failure is one printed line."""
    env_cfg, ppo_cfg = build_configs(args)
    iterations = max_iterations(args, env_cfg.device)
    check_size(env_cfg.num_envs, env_cfg.device, ppo_cfg["num_steps_per_env"])
    check_log_root(args.log_root)
    start = 0
    if args.resume:  # rsl-rl stores the index of the last finished iteration: the run continues after it
        start = int(check_checkpoint(args.resume).get("iter", -1)) + 1
        if start >= iterations:
            raise TrainError(
                f"{args.resume} has done {start} of the training's {iterations} iterations: nothing left to "
                "continue (--max-iterations counts the whole training)"
            )
    init_from = default_init(args, env_cfg.device)
    if init_from:
        check_checkpoint(init_from)
    from hopnewton.physics.asset import read_asset

    read_asset(env_cfg.sim.asset)  # a missing or malformed USD fails here, before anything is written
    import torch

    quiet_warp()

    from hopnewton.env.env import HopEnv

    threads = cpu_threads() if env_cfg.device == "cpu" else None
    if threads is not None:
        torch.set_num_threads(threads)
    t_start = time.time()
    torch.manual_seed(ppo_cfg["seed"])
    rank = int(os.environ.get("RANK", "0"))
    env = HopEnv(env_cfg)
    weights = args.resume or init_from
    if weights and world_size() == 1:  # a checkpoint of another shape fails here, before the run dir exists
        # a copy: the runner writes keys into its cfg (multi_gpu), which config.json must not record
        probe = build_runner(env, copy.deepcopy(ppo_cfg), env_cfg.device)
        load_checkpoint(probe, weights, env_cfg.device)
    config = run_config_dict(args.task, iterations, env_cfg, ppo_cfg, args.resume, init_from)
    cont = continuation(args.resume, start, config, env_cfg) if args.resume else None
    log_dir = None
    if rank == 0:
        log_dir = make_log_dir(args.log_root, args.task, args.run_name)
        (log_dir / "config.json").write_text(json.dumps(config, indent=2))
    from hopnewton.rl.runner import HopRunner, TimeUp

    progress = {"total_iterations": iterations - start, "time_limit_s": args.time_limit_s, "start": start}
    if cont is not None:
        progress["prior_rows"] = cont.rows
    runner = HopRunner(env, ppo_cfg, str(log_dir) if log_dir else None, env_cfg.device, progress)
    if args.resume:
        load_checkpoint(runner, args.resume, env_cfg.device)
        runner.current_learning_iteration = start
    if init_from:
        load_checkpoint(runner, init_from, env_cfg.device, weights_only=True)
    if log_dir:
        threads_text = f" ({torch.get_num_threads()} torch threads)" if env_cfg.device == "cpu" else ""
        print(
            f"[hopnewton] task {args.task} | {env_cfg.num_envs} envs on {env_cfg.device}{threads_text} | {iterations} "
            f"iterations | logs {log_dir}",
            flush=True,
        )
        if init_from and not args.init_from:
            print(
                f"[hopnewton] starting from the committed policy {portable_path(init_from)} (the CPU default: a "
                "2-core CPU does not learn to hop from scratch in minutes); --from-scratch starts from random weights",
                flush=True,
            )
    printer = runner.logger
    stopped = False
    try:
        runner.learn(num_learning_iterations=iterations - start)
    except TimeUp:
        stopped = True
        if log_dir:
            runner.save(str(log_dir / f"model_{runner.current_learning_iteration}.pt"))
            runner.logger.stop_logging_writer()
    if log_dir:
        from hopnewton.rl.export import export_policy

        paths = export_policy(runner, log_dir / "exported", args.task, env_cfg)
        printer.write_csv(log_dir / "progress.csv")
        record = run_record(args, env_cfg, ppo_cfg, printer.done, time.time() - t_start, iterations, start, stopped)
        record = whole_record(record, cont)
        (log_dir / "record.json").write_text(json.dumps(record, indent=2))
        print(f"[hopnewton] exported {paths['jit']} and {paths['onnx']}", flush=True)
        if args.final_eval and final_eval is not None:
            try:
                final_eval(log_dir, args.task, env_cfg)
            except Exception as exc:  # the run is saved and exported; a failed look at it must not hide that
                print(f"[hopnewton] the final evaluation failed ({first_line(exc)})", flush=True)
    return log_dir


def run_config_dict(
    task: str, iterations: int, env_cfg, ppo_cfg: dict, resume: str | None = None, init_from: str | None = None
) -> dict:
    """A run's ``config.json`` as plain JSON values: task, budget, where it started, the env (its asset path made
    portable) and PPO configs."""
    config = {"task": task, "max_iterations": iterations, "resume": resume}
    config["init_from"] = portable_path(init_from) if init_from else None
    config.update(env=to_jsonable(env_cfg), ppo=to_jsonable(ppo_cfg))
    config["env"]["sim"]["asset"] = portable_path(env_cfg.sim.asset)
    return json.loads(json.dumps(config))


def portable_path(path) -> str:
    """``path`` relative to the project when it lies inside it (so another clone uses its own asset)."""
    from hopnewton import DATA_ROOT

    p = Path(path).resolve()
    try:
        return str(p.relative_to(DATA_ROOT))
    except ValueError:
        return str(p)
