"""``scripts/benchmark.py``: its options and the run."""

from __future__ import annotations

import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Literal

from tyro.conf import arg

from hopnewton import REPO_ROOT
from hopnewton.tools.benchmark.config import (
    CPU_NUM_ENVS,
    CUDA_NUM_ENVS,
    DEFAULT_SWEEP,
    GROUPS,
    QUICK_CPU_NUM_ENVS,
    BenchConfig,
    BenchmarkError,
)
from hopnewton.tools.benchmark.measure import measure_num_envs
from hopnewton.tools.benchmark.mujoco_c import measure_mujoco_c
from hopnewton.tools.benchmark.report import _num_cores, collect_meta, device_name, failures, save
from hopnewton.tools.benchmark.sweep import measure_profile, measure_sweep
from hopnewton.util.cli import nargs, parse
from hopnewton.util.outputs import fresh_dir


def run_benchmark(cfg: BenchConfig) -> dict:
    """Every measurement of ``cfg``; writes the JSON after each N and the Markdown and plot at the end."""
    import warp as wp

    wp.config.log_level = wp.LOG_WARNING
    wp.config.quiet = True
    wp.init()
    results: dict = {"meta": collect_meta(cfg), "rows": [], "mujoco_c": [], "sweep": [], "profile": None}
    print(f"[bench] {results['meta']['device_name']} ({cfg.device}) -> {cfg.out_dir}", flush=True)
    t0 = time.perf_counter()
    want_mjc = "mujoco-c" not in cfg.skip
    snapshot = None
    try:
        for n in cfg.num_envs:
            rows, snap, info = measure_num_envs(cfg, n, want_mjc and snapshot is None)
            results["rows"] += rows
            snapshot = snapshot or snap
            if "resolved_options" in info:
                results.setdefault("resolved_options", info["resolved_options"])
            results.setdefault("nonfinite_resets", {})[str(n)] = info.get("nonfinite_resets")
            if want_mjc and snapshot is not None and not results["mujoco_c"]:
                from hopnewton.physics.sim import SimConfig

                sim_cfg = SimConfig()
                threads = sorted({1, cfg.mujoco_c_threads or _num_cores()})
                results["mujoco_c"] = measure_mujoco_c(
                    snapshot,
                    sim_cfg.physics_dt_s,
                    sim_cfg.substeps,
                    cfg.steps,
                    cfg.repeats,
                    cfg.mujoco_c_batch,
                    threads,
                )
            save(results, cfg.out_dir)
        if want_mjc and snapshot is None:
            results["mujoco_c"] = [
                {"threads": 1, "label": "1 core", "env_steps_per_s": None, "error": "no env was built for its states"}
            ]
        if cfg.sweep:
            results["sweep"] = measure_sweep(cfg)
            save(results, cfg.out_dir)
        if cfg.profile:
            results["profile"] = measure_profile(cfg)
    finally:
        results["meta"]["wall_s"] = time.perf_counter() - t0
        save(results, cfg.out_dir, final=True)
    print(f"[bench] done in {results['meta']['wall_s']:.0f} s: {cfg.out_dir}", flush=True)
    return results


def _json_arg(text: str, what: str):
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise BenchmarkError(f"{what} is not valid JSON ({exc.msg} at column {exc.colno}): {text}") from None


@dataclass
class BenchArgs:
    """Throughput of the hopper stack on one device, from raw mujoco_warp to a PPO iteration, against MuJoCo C on
    the same machine: ``scripts/benchmark.py``'s options (None: the default of the device, or of --quick)."""

    device: str | None = None
    """cpu or cuda:K (default: cuda:0 when available)."""
    num_envs: Annotated[tuple[int, ...] | None, nargs(int, metavar="N")] = None
    """Numbers of envs (default CUDA 1024 4096 16384 65536; CPU 16 64 256, --quick 4 16: config.py's)."""
    steps: int | None = None
    """Control steps per timed repeat (default 50; --quick 5)."""
    repeats: int | None = None
    """Timed repeats, median reported (default 5; --quick 2)."""
    warmup: int | None = None
    """Untimed steps before each measurement (default 5; --quick 1)."""
    train_iterations: int | None = None
    """Timed PPO iterations (default 3; --quick 1)."""
    quick: bool = False
    """Smoke run: few steps, repeats and iterations."""
    task: str = "hop_forward"
    """Task whose env and PPO configs are used."""
    solver_options: Annotated[str, arg(metavar="JSON")] = "{}"
    """SolverMuJoCo options for every main-table measurement, e.g. '{"iterations": 1, "ls_iterations": 4}'."""
    sweep_options: bool = False
    """Also time a few solver option sets at one N (each set as is, not merged with --solver-options)."""
    sweep_num_envs: int | None = None
    """N of the sweep (default 4096 CUDA, 64 CPU)."""
    sweep_sets: Annotated[str | None, arg(metavar="JSON")] = None
    """JSON list of option objects replacing the default sets."""
    profile: bool = False
    """Per-kernel times of one env step (CUDA)."""
    profile_num_envs: int = 4096
    """N of the profile."""
    actions: Literal["random", "zero"] = "random"
    """Actions of the env rows: random (uniform in [-1, 1], fixed per env) or zero (throttle 0.5)."""
    no_graph: bool = False
    """Eager launches instead of graph replay."""
    skip: Annotated[tuple[str, ...], nargs(str, "*", choices=tuple(GROUPS))] = ()
    """Groups to leave out."""
    mujoco_c_batch: int | None = None
    """MuJoCo C rollouts (default 128; --quick 16)."""
    mujoco_c_threads: int = 0
    """Threads of the all-cores row (0: every core)."""
    seed: int = 0
    """Seed of the actions and initial states."""
    out: Path | None = None
    """Output folder (default: a new out/benchmarks/<device-name>/<time>/)."""
    overwrite: bool = False
    """Write into --out even if it is not empty."""


def parse_args(argv: list[str] | None = None) -> BenchConfig:
    """The command line as ``BenchArgs``, resolved into the run's ``BenchConfig``."""
    argv = list(sys.argv[1:] if argv is None else argv)
    a = parse(BenchArgs, argv)

    from hopnewton.rl.train_args import default_device
    from hopnewton.util.limits import ResourceError, check_num_envs

    device = a.device or default_device()
    try:
        check_num_envs(1, device)  # an unknown or absent device fails here, with one line
    except ResourceError as exc:
        raise BenchmarkError(str(exc)) from None
    cuda = device.startswith("cuda")

    def pick(value, default, quick):
        return value if value is not None else (quick if a.quick else default)

    if a.num_envs:
        num_envs = tuple(a.num_envs)
    else:
        num_envs = CUDA_NUM_ENVS if cuda else (QUICK_CPU_NUM_ENVS if a.quick else CPU_NUM_ENVS)
    solver_options = _json_arg(a.solver_options, "--solver-options")
    sweep_sets = tuple(_json_arg(a.sweep_sets, "--sweep-sets")) if a.sweep_sets else DEFAULT_SWEEP
    out = a.out or fresh_dir(REPO_ROOT / "out" / "benchmarks" / device_name(device))
    return BenchConfig(
        device=device,
        num_envs=num_envs,
        out_dir=out,
        steps=pick(a.steps, 50, 5),
        repeats=pick(a.repeats, 5, 2),
        warmup=pick(a.warmup, 5, 1),
        train_iterations=pick(a.train_iterations, 3, 1),
        task=a.task,
        solver_options=solver_options,
        actions=a.actions,
        use_graph=not a.no_graph,
        skip=tuple(a.skip),
        sweep=a.sweep_options,
        sweep_num_envs=a.sweep_num_envs or (4096 if cuda else 64),
        sweep_sets=sweep_sets,
        profile=a.profile,
        profile_num_envs=a.profile_num_envs,
        mujoco_c_batch=pick(a.mujoco_c_batch, 128, 16),
        mujoco_c_threads=a.mujoco_c_threads,
        seed=a.seed,
        overwrite=a.overwrite,
        argv=argv,
    )


def main(argv: list[str] | None = None) -> int:
    """Exit status: 0 when every measurement ran, 1 when one failed, 2 for a bad option (nothing run or written)."""
    from hopnewton import quiet_warp
    from hopnewton.util.cli import run_cli
    from hopnewton.util.outputs import OutputError, check_output_dir

    failed: list[str] = []

    def body() -> None:
        quiet_warp()  # no init banner before a one-line error
        cfg = parse_args(argv)
        cfg.check_resources()
        check_output_dir(cfg.out_dir, cfg.overwrite)
        failed.extend(failures(run_benchmark(cfg)))
        if failed:
            print(f"[bench] {len(failed)} measurement(s) failed:", file=sys.stderr)
            for line in failed:
                print(f"[bench]   {line}", file=sys.stderr)

    status = run_cli(body, (BenchmarkError, OutputError))
    return status or (1 if failed else 0)
