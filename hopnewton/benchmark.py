"""Throughput benchmark behind ``scripts/benchmark.py``: from raw mujoco_warp up to a PPO iteration.

For each number of envs N, one :class:`hopnewton.env.HopEnv` is built and these are timed on it,
each graph-captured (Warp graphs, CUDA and CPU) unless ``--no-graph``:

===============  ===============================================================================
``mjwarp_step``  ``mujoco_warp.step(m, d)`` x substeps on the env's own ``solver.mjw_model`` /
                 ``mjw_data``: the ceiling for anything built on Newton + mujoco_warp
``solver_step``  ``SolverMuJoCo.step`` x substeps: Newton's push (state -> mjw_data) and pull
``sim_step``     ``HopperSim.step``: + the rotor wrench and readout kernels of every substep
``env_graph``    the env's whole device step (motor, substeps, rewards, terminations, resets,
                 observations), graph replay only
``env_step``     ``HopEnv.step(actions)``: the rsl-rl VecEnv call (+ torch copies, episode log)
``train``        one rsl-rl ``OnPolicyRunner.learn`` iteration at the task's PPO config
                 (num_steps_per_env env steps + the PPO update), split into collect and update
===============  ===============================================================================

The paper's engine, MuJoCo C, steps the same compiled model (``solver.mj_model``, the template
world Newton hands to mujoco_warp) through ``mujoco.rollout`` on one core and on every core, from
the env's world states and with the same applied body wrenches the raw GPU rows keep applying.

One env-step is one control step: ``substeps`` (10) physics steps of 1 ms. Times are wall-clock
with the device synchronized before and after each repeat of ``steps`` control steps, warm-up
excluded; a row reports the median over the repeats. A failing measurement (out of memory at
large N, say) becomes a row with an ``error`` and the run goes on; the exit status is then 1. Bad
options (an unknown task or device, a size that cannot fit: :func:`hopnewton.limits.check_num_envs`,
an output folder that cannot be written or already holds results) are refused before anything runs,
with one line and exit status 2. The outputs go to a new ``out/benchmarks/<device-name>/<time>/`` unless ``--out``
names another folder (the committed results: ``--out docs/benchmarks/<device-name> --overwrite``).
``benchmark.json`` is rewritten after each N (so a killed run keeps what it measured); ``benchmark.md``
and ``throughput.png`` at the end.
"""

from __future__ import annotations

import contextlib
import copy
import dataclasses
import gc
import io
import json
import os
import platform
import re
import statistics
import subprocess
import sys
import tempfile
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from hopnewton import REPO_ROOT
from hopnewton.cli import ArgumentParser
from hopnewton.outputs import fresh_dir

CUDA_NUM_ENVS = (1024, 4096, 16384, 65536)
CPU_NUM_ENVS = (16, 64, 256)
QUICK_CPU_NUM_ENVS = (4, 16)

MEASUREMENTS: dict[str, str] = {
    "mjwarp_step": "mujoco_warp.step only",
    "solver_step": "SolverMuJoCo.step (Newton push/pull)",
    "sim_step": "HopperSim.step (+ rotor wrench, readouts)",
    "env_graph": "HopEnv device step (graph replay)",
    "env_step": "HopEnv.step (VecEnv API)",
    "train": "PPO iteration (collect + update)",
}
RAW = "mjwarp_step"
GROUPS: dict[str, tuple[str, ...]] = {
    "physics": ("mjwarp_step", "solver_step", "sim_step"),
    "env": ("env_graph", "env_step"),
    "train": ("train",),
    "mujoco-c": (),
}

DEFAULT_SWEEP: tuple[dict, ...] = (
    {},
    {"iterations": 10, "ls_iterations": 10},
    {"iterations": 1, "ls_iterations": 4},
    {"cone": "elliptic"},
    {"integrator": "euler"},
)
"""Option sets of ``--sweep-options``, each used as is (not merged with ``--solver-options``).
{} is Newton's defaults."""


MUJOCO_C_BYTES_PER_SUBSTEP = 256
"""Host bytes of one rollout's recorded MuJoCo C state per physics step (~30 float64)."""


class BenchmarkError(ValueError):
    """A user error (bad option): printed as one line, exit status 2."""


@dataclass
class BenchConfig:
    """What to measure and how often. Counts are control steps (one = ``substeps`` physics steps)."""

    device: str
    """Warp/torch device, "cpu" or "cuda:K"."""
    num_envs: tuple[int, ...]
    """Numbers of envs (worlds) of the main table."""
    out_dir: Path
    """Where benchmark.json, benchmark.md and throughput.png go."""
    steps: int = 50
    """Control steps per timed repeat."""
    repeats: int = 5
    """Timed repeats per measurement; rows report the median."""
    warmup: int = 5
    """Untimed control steps before each measurement (after graph capture)."""
    train_iterations: int = 3
    """Timed PPO iterations (after one untimed warm-up iteration)."""
    task: str = "hop_forward"
    """Task whose env and PPO configs are used."""
    solver_options: dict = field(default_factory=dict)
    """SimConfig.solver_options (SolverMuJoCo keyword arguments) for every measurement of the main table."""
    actions: str = "random"
    """"random" (uniform in [-1, 1], fixed per env) or "zero" (throttle 0.5) actions for the env rows."""
    use_graph: bool = True
    """Capture every timed step as a Warp graph (False: eager launches, for comparison)."""
    skip: tuple[str, ...] = ()
    """Groups of GROUPS left out."""
    sweep: bool = False
    """Also time each option set of ``sweep_sets`` at ``sweep_num_envs`` envs."""
    sweep_num_envs: int = 4096
    sweep_sets: tuple[dict, ...] = DEFAULT_SWEEP
    profile: bool = False
    """Per-kernel device times of one eager env step (CUDA only)."""
    profile_num_envs: int = 4096
    mujoco_c_batch: int = 128
    """Rollouts per MuJoCo C measurement (spread over the threads)."""
    mujoco_c_threads: int = 0
    """Threads of the 'all cores' MuJoCo C row; 0 = the cores this process may use."""
    seed: int = 0
    overwrite: bool = False
    """Write into a non-empty ``out_dir`` (replacing its benchmark files); without it such a folder is refused."""
    argv: list[str] = field(default_factory=list)

    def __post_init__(self):
        for name in ("steps", "repeats", "train_iterations", "sweep_num_envs", "profile_num_envs", "mujoco_c_batch"):
            if getattr(self, name) <= 0:
                raise BenchmarkError(f"{name.replace('_', '-')} must be positive, got {getattr(self, name)}")
        if self.warmup < 0:
            raise BenchmarkError(f"warmup must be >= 0, got {self.warmup}")
        if not self.num_envs or min(self.num_envs) <= 0:
            raise BenchmarkError(f"num-envs must be positive integers, got {list(self.num_envs)}")
        if self.actions not in ("random", "zero"):
            raise BenchmarkError(f"actions must be 'random' or 'zero', got {self.actions!r}")
        unknown = set(self.skip) - set(GROUPS)
        if unknown:
            raise BenchmarkError(f"unknown --skip group(s) {sorted(unknown)}; choose from {list(GROUPS)}")
        if not isinstance(self.solver_options, dict):
            raise BenchmarkError("solver options must be a JSON object")
        if not all(isinstance(s, dict) for s in self.sweep_sets):
            raise BenchmarkError("sweep sets must be a JSON list of objects")

    def check_resources(self) -> None:
        """The task exists, and the largest env of each kind (with its PPO runner) fits the device; BenchmarkError."""
        import tasks
        from hopnewton.limits import PPO_BYTES_PER_ENV_STEP, ResourceError, check_num_envs
        from hopnewton.sim import SimConfig

        try:
            _, ppo_cfg = tasks.load(self.task)
        except tasks.UnknownTaskError as exc:
            raise BenchmarkError(str(exc)) from None
        n = max(self.num_envs)
        ppo = n * int(ppo_cfg["num_steps_per_env"]) * PPO_BYTES_PER_ENV_STEP if self.enabled("train") else 0
        mjc = self.mujoco_c_batch * self.steps * SimConfig().substeps * MUJOCO_C_BYTES_PER_SUBSTEP
        sizes = [("--num-envs", n, ppo, 0 if "mujoco-c" in self.skip else mjc)]
        if self.sweep:
            sizes.append(("--sweep-num-envs", self.sweep_num_envs, 0, 0))
        if self.profile:
            sizes.append(("--profile-num-envs", self.profile_num_envs, 0, 0))
        try:
            for label, num_envs, extra, host in sizes:
                check_num_envs(num_envs, self.device, extra_bytes=extra, host_bytes=host, label=label)
        except ResourceError as exc:
            raise BenchmarkError(str(exc)) from None

    def enabled(self, measurement: str) -> bool:
        return not any(measurement in GROUPS[g] for g in self.skip)


# ------------------------------------------------------------------------------------------ helpers


def _error_text(exc: BaseException) -> str:
    lines = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {lines[0][:300] if lines else ''}".rstrip(": ")


def _sync(device) -> None:
    """Wait for all work on the device (Warp's and torch's streams)."""
    import warp as wp

    wp.synchronize_device(device)
    if device.is_cuda:
        import torch

        torch.cuda.synchronize(torch.device(str(device)))


def _rss_bytes() -> int | None:
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, IndexError):
        return None


def _mem_used(device) -> tuple[int | None, str]:
    """(bytes in use, how measured): Warp mempool + torch allocations on CUDA, process RSS on the CPU."""
    import warp as wp

    if not device.is_cuda:
        return _rss_bytes(), "process RSS"
    import torch

    tdev = torch.device(str(device))
    if wp.is_mempool_enabled(device):
        return wp.get_mempool_used_mem_current(device) + torch.cuda.memory_allocated(tdev), "warp mempool + torch"
    return device.total_memory - device.free_memory, "cudaMemGetInfo"


def _mem_delta(before: tuple[int | None, str], after: tuple[int | None, str]) -> int | None:
    if before[0] is None or after[0] is None:
        return None
    return after[0] - before[0]


def _array_bytes(*roots, max_depth: int = 4) -> int:
    """Bytes of the distinct Warp arrays reachable from ``roots`` through dataclasses, dicts, lists and
    objects of newton / mujoco_warp / hopnewton (e.g. a mujoco_warp Data, a Newton Model)."""
    import warp as wp

    modules = ("newton", "mujoco_warp", "hopnewton", "types")
    seen: set[int] = set()
    sizes: dict[int, int] = {}

    def visit(obj, depth: int) -> None:
        if isinstance(obj, wp.array):
            if obj.ptr:
                nbytes = obj.capacity or obj.size * wp.types.type_size_in_bytes(obj.dtype)
                sizes[obj.ptr] = max(sizes.get(obj.ptr, 0), int(nbytes))
            return
        if depth > max_depth or id(obj) in seen:
            return
        seen.add(id(obj))
        if isinstance(obj, dict):
            children = list(obj.values())
        elif isinstance(obj, list | tuple):
            children = list(obj)
        elif hasattr(obj, "__dict__") and type(obj).__module__.split(".")[0] in modules:
            children = list(vars(obj).values())
        else:
            return
        for child in children:
            visit(child, depth + 1)

    for root in roots:
        visit(root, 0)
    return sum(sizes.values())


def _time_steps(step: Callable[[], None], device, steps: int, repeats: int, warmup: int) -> list[float]:
    """Seconds for ``steps`` calls of ``step``, once per repeat, device synchronized around each repeat."""
    for _ in range(warmup):
        step()
    _sync(device)
    times = []
    for _ in range(repeats):
        _sync(device)
        t0 = time.perf_counter()
        for _ in range(steps):
            step()
        _sync(device)
        times.append(time.perf_counter() - t0)
    return times


CONTAINS: tuple[tuple[str, str], ...] = (
    ("env_step", "env_graph"),
    ("env_graph", "sim_step"),
    ("sim_step", "solver_step"),
    ("solver_step", "mjwarp_step"),
)
"""(outer, inner): every outer layer's step does all of the inner one's work and more, so it cannot be faster."""


def _time_interleaved(
    steps: dict[str, Callable[[], None]], device, n_steps: int, repeats: int, warmup: int
) -> dict[str, list[float]]:
    """Seconds for ``n_steps`` calls of each step, ``repeats`` rounds; in each round every layer runs once, in an
    order rotated round by round, so all layers are timed over the same stretch of the rollout (the same states,
    the same clock and thermal state) rather than one after another."""
    names = list(steps)
    for name in names:
        for _ in range(warmup):
            steps[name]()
    _sync(device)
    times: dict[str, list[float]] = {name: [] for name in names}
    for r in range(repeats):
        for name in names[r % len(names) :] + names[: r % len(names)]:
            _sync(device)
            t0 = time.perf_counter()
            for _ in range(n_steps):
                steps[name]()
            _sync(device)
            times[name].append(time.perf_counter() - t0)
    return times


def _spread(seconds: list[float]) -> float | None:
    """(slowest - fastest) / median of the repeats' times: the noise a comparison of two rows must allow."""
    if not seconds:
        return None
    med = statistics.median(seconds)
    return (max(seconds) - min(seconds)) / med if med > 0 else None


def _row(measurement: str, num_envs: int, **kw) -> dict:
    row = {
        "measurement": measurement,
        "label": MEASUREMENTS[measurement],
        "num_envs": num_envs,
        "env_steps_per_s": None,
        "substeps_per_s": None,
        "ms_per_step": None,
        "seconds": None,
        "mem_bytes": None,
        "mem_method": None,
        "error": None,
    }
    row.update(kw)
    return row


def _timed_row(measurement: str, num_envs: int, substeps: int, steps: int, seconds: list[float], **kw) -> dict:
    rates = [num_envs * steps / t for t in seconds]
    rate = statistics.median(rates)
    return _row(
        measurement,
        num_envs,
        env_steps_per_s=rate,
        substeps_per_s=rate * substeps,
        ms_per_step=1e3 * num_envs / rate,
        seconds=seconds,
        spread=_spread(seconds),
        steps=steps,
        **kw,
    )


def _print_row(row: dict) -> None:
    head = f"[bench] N={row['num_envs']:>6} {row['measurement']:<12}"
    if row["error"]:
        print(f"{head} FAILED {row['error']}", flush=True)
        return
    extra = ""
    if row["measurement"] == "train":
        share = 100 * row["update_fraction"]
        extra = f" | collect {row['collect_s']:.3f} s update {row['update_s']:.3f} s ({share:.0f}%)"
    print(f"{head} {row['env_steps_per_s']:>12.4g} env-steps/s  {row['ms_per_step']:8.3f} ms/step{extra}", flush=True)


# ------------------------------------------------------------------------------------- environment


def _slug(text: str) -> str:
    return re.sub(r"[^a-z0-9]+", "-", text.lower()).strip("-") or "device"


def device_name(device: str) -> str:
    """A short name for the output folder: "cpu", or the GPU's name (e.g. "nvidia-h100-80gb-hbm3")."""
    import warp as wp

    dev = wp.get_device(device)
    if not dev.is_cuda:
        return "cpu"
    return _slug(dev.name)


def _nvidia_smi() -> str | None:
    query = "name,driver_version,memory.total,clocks.max.sm,power.limit,pstate"
    try:
        out = subprocess.run(
            ["nvidia-smi", f"--query-gpu={query}", "--format=csv,noheader"],
            capture_output=True,
            text=True,
            timeout=15,
            check=False,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return f"{query}: {out.stdout.strip()}" if out.returncode == 0 else None


def _git() -> dict:
    def git(*args):
        try:
            out = subprocess.run(["git", *args], cwd=REPO_ROOT, capture_output=True, text=True, timeout=10, check=False)
        except (OSError, subprocess.SubprocessError):
            return None
        return out.stdout.strip() if out.returncode == 0 else None

    status = git("status", "--porcelain", "--untracked-files=no")
    return {"commit": git("rev-parse", "HEAD"), "dirty": bool(status) if status is not None else None}


def _cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _num_cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


def collect_meta(cfg: BenchConfig) -> dict:
    """Machine, card, driver and package versions, and the settings of this run."""
    import importlib.metadata as md

    import torch
    import warp as wp

    versions = {"python": platform.python_version()}
    for pkg in ("warp-lang", "newton", "mujoco", "mujoco-warp", "torch", "rsl-rl-lib", "numpy"):
        try:
            versions[pkg] = md.version(pkg)
        except md.PackageNotFoundError:
            versions[pkg] = None
    dev = wp.get_device(cfg.device)
    meta = {
        "timestamp": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "command": "python scripts/benchmark.py " + " ".join(cfg.argv),
        "device": cfg.device,
        "device_name": dev.name,
        "versions": versions,
        "platform": platform.platform(),
        "cpu": _cpu_model(),
        "cpu_cores": _num_cores(),
        "git": _git(),
        "settings": {
            k: (str(v) if isinstance(v, Path) else v)
            for k, v in dataclasses.asdict(cfg).items()
            if k not in ("argv", "out_dir")
        },
    }
    if dev.is_cuda:
        driver = wp.get_cuda_driver_version()
        meta["cuda"] = {
            "torch_device_name": torch.cuda.get_device_name(torch.device(cfg.device)),
            "driver_version": ".".join(str(x) for x in driver) if isinstance(driver, tuple) else driver,
            "torch_cuda": torch.version.cuda,
            "warp_toolkit": wp.get_cuda_toolkit_version(),
            "memory_total_bytes": dev.total_memory,
            "sm_count": torch.cuda.get_device_properties(torch.device(cfg.device)).multi_processor_count,
            "mempool_enabled": wp.is_mempool_enabled(dev),
            "nvidia_smi": _nvidia_smi(),
        }
    return meta


def _resolved_options(solver) -> dict:
    """The MuJoCo options the solver ended up with (after Newton's defaults)."""
    import mujoco

    opt = solver.mj_model.opt
    return {
        "iterations": int(opt.iterations),
        "ls_iterations": int(opt.ls_iterations),
        "solver": mujoco.mjtSolver(opt.solver).name,
        "cone": mujoco.mjtCone(opt.cone).name,
        "integrator": mujoco.mjtIntegrator(opt.integrator).name,
        "tolerance": float(f"{opt.tolerance:.3g}"),
        "njmax": int(getattr(solver.mjw_data, "njmax", -1)),
        "nconmax": int(getattr(solver.mjw_data, "naconmax", -1)),
    }


# ------------------------------------------------------------------------------------ measurements


def _make_env(cfg: BenchConfig, num_envs: int, solver_options: dict):
    import tasks
    from hopnewton.env import HopEnv

    env_cfg, ppo_cfg = tasks.load(cfg.task)
    env_cfg.num_envs = num_envs
    env_cfg.device = cfg.device
    env_cfg.seed = cfg.seed
    env_cfg.use_graph = cfg.use_graph
    env_cfg.sim.solver_options = dict(solver_options)
    env = HopEnv(env_cfg)
    if {"iterations", "ls_iterations"} & set(solver_options):
        # mujoco_warp prints a line per world and substep that hits an iteration limit (wp.printf in the
        # solver kernels); with few iterations that floods the output and the timing. Counted instead: see
        # _iteration_limit_fractions. Set before the first step, since the flag is compiled into the kernels.
        import mujoco_warp

        limits = mujoco_warp.OverflowType.ITERATIONS | mujoco_warp.OverflowType.LS_ITERATIONS
        opt = env.sim.solver.mjw_model.opt
        opt.warn_overflow = int(opt.warn_overflow) & ~int(limits)
    return env, ppo_cfg


def _iteration_limit_fractions(solver) -> dict:
    """Fractions of worlds whose solver / line search hit its iteration limit since ``overflow`` was zeroed."""
    import mujoco_warp

    bits = solver.mjw_data.overflow.numpy()
    return {
        "iteration_limit_worlds": float((bits & int(mujoco_warp.OverflowType.ITERATIONS) != 0).mean()),
        "ls_iteration_limit_worlds": float((bits & int(mujoco_warp.OverflowType.LS_ITERATIONS) != 0).mean()),
    }


def _make_actions(cfg: BenchConfig, num_envs: int):
    import torch

    dev = torch.device(cfg.device)
    if cfg.actions == "zero":
        return torch.zeros(num_envs, 4, device=dev)
    gen = torch.Generator(device="cpu").manual_seed(cfg.seed)
    return (2.0 * torch.rand(num_envs, 4, generator=gen) - 1.0).to(dev)


def _warm_env(env, actions, warmup: int) -> None:
    # Step 1 runs eagerly (compiles, allocates), step 2 captures the graph; then `warmup` more.
    for _ in range(2 + warmup):
        env.step(actions)
    _sync(env.wp_device)


def _physics_steps(env, use_graph: bool) -> dict[str, Callable[[], None]]:
    """One control step of each physics-only layer, on the env's own sim and solver (graph-captured)."""
    import mujoco_warp

    from hopnewton.graph import CapturedStep

    sim = env.sim
    solver = sim.solver
    dev = sim.device
    substeps = sim.config.substeps
    dt = sim.config.physics_dt_s
    scoped = getattr(solver, "_scoped_mujoco_warp_execution", contextlib.nullcontext)

    def mjwarp() -> None:
        import warp as wp

        with wp.ScopedDevice(dev), scoped():
            for _ in range(substeps):
                mujoco_warp.step(solver.mjw_model, solver.mjw_data)

    def solver_steps() -> None:
        a, b = sim.state_0, sim.state_1
        for _ in range(substeps):
            solver.step(a, b, sim.control, None, dt)
            a, b = b, a  # substeps is even: ends where it started

    return {
        "mjwarp_step": CapturedStep(mjwarp, dev, enabled=use_graph),
        "solver_step": CapturedStep(solver_steps, dev, enabled=use_graph),
        "sim_step": CapturedStep(sim.step, dev, enabled=use_graph),
    }


def _captured(step: Callable[[], None]) -> Callable[[], None]:
    """Run a CapturedStep twice (eager warm-up, then capture) so that what is timed is graph replay."""
    step()
    step()
    return step


def _mujoco_c_states(solver, max_states: int) -> dict:
    """Full-physics states and applied body wrenches of the first worlds, for MuJoCo C rollouts."""
    import mujoco
    import numpy as np

    mj = copy.copy(solver.mj_model)
    data = mujoco.MjData(mj)
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    qpos = solver.mjw_data.qpos.numpy()
    qvel = solver.mjw_data.qvel.numpy()
    xfrc = solver.mjw_data.xfrc_applied.numpy().reshape(qpos.shape[0], -1)
    k = min(max_states, qpos.shape[0])
    states = np.empty((k, mujoco.mj_stateSize(mj, spec)))
    for i in range(k):
        data.qpos[:] = qpos[i]
        data.qvel[:] = qvel[i]
        data.time = 0.0
        mujoco.mj_getState(mj, data, states[i], spec)
    return {"model": mj, "states": states, "xfrc": xfrc[:k].astype(np.float64)}


def measure_mujoco_c(
    snapshot: dict, physics_dt_s: float, substeps: int, steps: int, repeats: int, batch: int, threads: list[int]
) -> list[dict]:
    """MuJoCo C env-steps/s through ``mujoco.rollout`` with 1 and with all threads."""
    import mujoco
    import numpy as np
    from mujoco import rollout

    mj = snapshot["model"]
    mj.opt.timestep = physics_dt_s
    k = snapshot["states"].shape[0]
    idx = np.arange(batch) % k
    init = snapshot["states"][idx]
    control = snapshot["xfrc"][idx][:, None, :]  # (batch, 1, nbody*6): the same wrench every step
    spec = int(mujoco.mjtState.mjSTATE_XFRC_APPLIED)
    nstep = steps * substeps
    nstate = init.shape[1]
    out = np.empty((batch, nstep, nstate))
    rows = []
    for nthread in threads:
        label = "1 core" if nthread == 1 else f"{nthread} threads (all cores)"
        try:
            datas = [mujoco.MjData(mj) for _ in range(nthread)]
            rollout.rollout(mj, datas, init, control, control_spec=spec, nstep=substeps)  # warm-up
            seconds = []
            for _ in range(repeats):
                t0 = time.perf_counter()
                rollout.rollout(mj, datas, init, control, control_spec=spec, nstep=nstep, state=out)
                seconds.append(time.perf_counter() - t0)
            rate = statistics.median(batch * steps / t for t in seconds)
            finite = bool(np.isfinite(out[:, -1]).all())
            rows.append(
                {
                    "threads": nthread,
                    "label": label,
                    "batch": batch,
                    "steps": steps,
                    "env_steps_per_s": rate,
                    "substeps_per_s": rate * substeps,
                    "seconds": seconds,
                    "finite": finite,
                    "error": None,
                }
            )
        except Exception as exc:  # noqa: BLE001 - a failed row is recorded, the run goes on
            traceback.print_exc()
            rows.append({"threads": nthread, "label": label, "env_steps_per_s": None, "error": _error_text(exc)})
        r = rows[-1]
        msg = r["error"] or f"{r['env_steps_per_s']:.4g} env-steps/s"
        print(f"[bench] MuJoCo C {label}: {msg}", flush=True)
    return rows


def _measure_train(env, ppo_cfg: dict, cfg: BenchConfig) -> dict:
    """Run rsl-rl's own learn loop for 1 + train_iterations iterations; collect/update times per iteration."""
    import torch

    from hopnewton.runner import TimingRunner

    dev = env.wp_device
    n = env.num_envs
    ppo_cfg = copy.deepcopy(ppo_cfg)
    ppo_cfg["seed"] = cfg.seed
    torch.manual_seed(cfg.seed)
    mem0 = _mem_used(dev)
    # ignore_cleanup_errors: a file TensorBoard's writer thread flushes while the folder is removed (seen once in CI:
    # "Directory not empty") must not turn a finished measurement into a failed row
    with tempfile.TemporaryDirectory(prefix="hopnewton-bench-", ignore_cleanup_errors=True) as log_dir:
        # A real (TensorBoard) log dir, so the logger's per-step bookkeeping is timed as in training.
        with contextlib.redirect_stdout(io.StringIO()):  # the runner prints its models
            runner = TimingRunner(env, ppo_cfg, log_dir, device=cfg.device, sync=lambda: _sync(dev))
        with contextlib.redirect_stdout(io.StringIO()):  # and the git diff it stores
            runner.learn(num_learning_iterations=1 + cfg.train_iterations)
        records = runner.logger.times
        mem1 = _mem_used(dev)
        runner = None
    timed = records[1:]
    collect = statistics.median(c for c, _ in timed)
    update_s = statistics.median(u for _, u in timed)
    iteration = statistics.median(c + u for c, u in timed)
    steps = int(ppo_cfg["num_steps_per_env"])
    rate = n * steps / iteration
    return _row(
        "train",
        n,
        env_steps_per_s=rate,
        substeps_per_s=rate * env.cfg.sim.substeps,
        ms_per_step=1e3 * n / rate,
        seconds=[c + u for c, u in timed],
        steps=steps,
        iterations=len(timed),
        iteration_s=iteration,
        collect_s=collect,
        update_s=update_s,
        update_fraction=statistics.median(u / (c + u) for c, u in timed),
        collect_seconds=[c for c, _ in timed],
        update_seconds=[u for _, u in timed],
        mem_bytes=_mem_delta(mem0, mem1),
        mem_method=mem0[1] + " delta (runner + rollout storage)",
    )


def _release(device) -> None:
    gc.collect()
    if device.is_cuda:
        import torch

        with contextlib.suppress(Exception):
            _sync(device)
        torch.cuda.empty_cache()


def measure_num_envs(cfg: BenchConfig, num_envs: int, want_mujoco_c: bool) -> tuple[list[dict], dict | None, dict]:
    """All rows of the main table for one N; also, if asked, a snapshot of world states for MuJoCo C."""
    import warp as wp

    dev = wp.get_device(cfg.device)
    wanted = [m for m in MEASUREMENTS if cfg.enabled(m)]
    rows: list[dict] = []
    snapshot = None
    info: dict = {}
    env = None
    try:
        mem0 = _mem_used(dev)
        env, ppo_cfg = _make_env(cfg, num_envs, cfg.solver_options)
        actions = _make_actions(cfg, num_envs)
        _warm_env(env, actions, cfg.warmup)
        env_mem = (_mem_delta(mem0, _mem_used(dev)), mem0[1] + " delta (env build + graph)")
        env_arrays = _array_bytes(env, env.sim, env.sim.solver, env.sim.model)
        info["resolved_options"] = _resolved_options(env.sim.solver)
        if want_mujoco_c:
            snapshot = _mujoco_c_states(env.sim.solver, cfg.mujoco_c_batch)
    except Exception as exc:  # noqa: BLE001
        traceback.print_exc()
        err = "env build: " + _error_text(exc)
        rows = [_row(m, num_envs, error=err) for m in wanted]
        for r in rows:
            _print_row(r)
        env = None
        _release(dev)
        return rows, None, info

    substeps = env.cfg.sim.substeps
    sim = env.sim
    physics_arrays = {
        "mjwarp_step": _array_bytes(sim.solver.mjw_model, sim.solver.mjw_data),
        "solver_step": _array_bytes(sim.solver.mjw_model, sim.solver.mjw_data, sim.model, sim.state_0, sim.state_1),
        "sim_step": _array_bytes(sim, sim.solver, sim.model),
    }

    def run(measurement: str, fn: Callable[[], dict]) -> None:
        if measurement not in wanted:
            return
        try:
            row = fn()
        except Exception as exc:  # noqa: BLE001
            traceback.print_exc()
            row = _row(measurement, num_envs, error=_error_text(exc))
        rows.append(row)
        _print_row(row)

    env_kw = {"mem_bytes": env_mem[0], "mem_method": env_mem[1], "array_bytes": env_arrays}
    layers: dict[str, Callable[[], None]] = {}
    kws: dict[str, dict] = {}
    if "env_step" in wanted:
        layers["env_step"], kws["env_step"] = (lambda: env.step(actions)), env_kw
    if "env_graph" in wanted:
        layers["env_graph"], kws["env_graph"] = env._step_graph, env_kw
    if any(m in wanted for m in GROUPS["physics"]):
        try:
            physics = _physics_steps(env, cfg.use_graph)
        except Exception as exc:  # noqa: BLE001
            traceback.print_exc()
            physics = {}
            for m in GROUPS["physics"]:
                if m in wanted:
                    rows.append(_row(m, num_envs, error=_error_text(exc)))
                    _print_row(rows[-1])
        for m, step in physics.items():
            if m in wanted:
                layers[m], kws[m] = _captured(step), {"array_bytes": physics_arrays[m]}
    if layers:
        sim.solver.mjw_data.overflow.zero_()  # mujoco_warp.step alone ORs the limit bits in

        def timed_layers() -> None:
            seconds = _time_interleaved(layers, dev, cfg.steps, cfg.repeats, cfg.warmup)
            for m in MEASUREMENTS:
                if m in layers:
                    row = _timed_row(m, num_envs, substeps, cfg.steps, seconds[m], interleaved=True, **kws[m])
                    if m == RAW:
                        row.update(_iteration_limit_fractions(sim.solver))
                    rows.append(row)
                    _print_row(row)

        try:
            timed_layers()
        except Exception as exc:  # noqa: BLE001
            traceback.print_exc()
            for m in layers:
                rows.append(_row(m, num_envs, error=_error_text(exc)))
                _print_row(rows[-1])
    run("train", lambda: _measure_train(env, ppo_cfg, cfg))
    with contextlib.suppress(Exception):
        info["nonfinite_resets"] = int(env._nonfinite_t.sum().item())
    env = physics = None  # noqa: F841 - drop the env, its graphs and the closures' references before the next N
    _release(dev)
    return rows, snapshot, info


def _sweep_one(cfg: BenchConfig, n: int, options: dict, dev) -> dict:
    t_build = time.perf_counter()
    env, _ = _make_env(cfg, n, options)
    actions = _make_actions(cfg, n)
    _warm_env(env, actions, cfg.warmup)
    row = {"build_s": time.perf_counter() - t_build, "resolved_options": _resolved_options(env.sim.solver)}
    seconds = _time_steps(lambda: env.step(actions), dev, cfg.steps, cfg.repeats, cfg.warmup)
    row["env_steps_per_s"] = statistics.median(n * cfg.steps / t for t in seconds)
    env.sim.solver.mjw_data.overflow.zero_()
    raw = _captured(_physics_steps(env, cfg.use_graph)[RAW])
    seconds = _time_steps(raw, dev, cfg.steps, cfg.repeats, cfg.warmup)
    row["raw_env_steps_per_s"] = statistics.median(n * cfg.steps / t for t in seconds)
    row.update(_iteration_limit_fractions(env.sim.solver))
    row["env_over_raw"] = row["env_steps_per_s"] / row["raw_env_steps_per_s"]
    row["nonfinite_resets"] = int(env._nonfinite_t.sum().item())
    return row


def measure_sweep(cfg: BenchConfig) -> list[dict]:
    """env_step and mjwarp_step throughput for each option set at ``sweep_num_envs`` envs."""
    import warp as wp

    dev = wp.get_device(cfg.device)
    n = cfg.sweep_num_envs
    rows = []
    for options in cfg.sweep_sets:
        row = {"options": options, "num_envs": n, "error": None}
        t_build = time.perf_counter()
        try:
            row.update(_sweep_one(cfg, n, options, dev))
        except Exception as exc:  # noqa: BLE001
            traceback.print_exc()
            row["error"] = _error_text(exc)
        row["build_s"] = row.get("build_s", time.perf_counter() - t_build)
        _release(dev)
        rows.append(row)
        if row["error"]:
            print(f"[bench] sweep {json.dumps(options)}: FAILED {row['error']}", flush=True)
        else:
            print(
                f"[bench] sweep {json.dumps(options)}: env {row['env_steps_per_s']:.4g} raw "
                f"{row['raw_env_steps_per_s']:.4g} env-steps/s (built in {row['build_s']:.1f} s)",
                flush=True,
            )
    return rows


def measure_profile(cfg: BenchConfig, top: int = 25) -> dict:
    """Device time per kernel of one eager env step (CUDA only), largest totals first."""
    import warp as wp

    dev = wp.get_device(cfg.device)
    n = cfg.profile_num_envs
    if not dev.is_cuda:
        return {"num_envs": n, "error": "skipped: per-kernel timing needs CUDA", "skipped": True}
    try:
        env, _ = _make_env(cfg, n, cfg.solver_options)
        actions = _make_actions(cfg, n)
        _warm_env(env, actions, cfg.warmup)
        graph_s = statistics.median(_time_steps(env._step_graph, dev, cfg.steps, cfg.repeats, 0)) / cfg.steps
        env._step_device()  # eager warm-up (the graph was captured from the same calls)
        _sync(dev)
        reps = 3
        wp.timing_begin(cuda_filter=wp.TIMING_KERNEL | wp.TIMING_MEMCPY | wp.TIMING_MEMSET)
        for _ in range(reps):
            env._step_device()
        results = wp.timing_end()
        del env
    except Exception as exc:  # noqa: BLE001
        traceback.print_exc()
        _release(dev)
        return {"num_envs": n, "error": _error_text(exc)}
    _release(dev)
    totals: dict[str, list[float]] = {}
    for r in results:
        t = totals.setdefault(r.name, [0.0, 0])
        t[0] += r.elapsed / reps
        t[1] += 1 / reps
    kernel_ms = sum(t for t, _ in totals.values())
    ranked = sorted(totals.items(), key=lambda kv: -kv[1][0])
    profile = {
        "num_envs": n,
        "error": None,
        "graph_ms_per_step": 1e3 * graph_s,
        "kernel_ms_per_step": kernel_ms,
        "launches_per_step": sum(c for _, c in totals.values()),
        "distinct_kernels": len(totals),
        "top": [
            {"name": name, "ms_per_step": ms, "calls_per_step": calls, "share": ms / kernel_ms if kernel_ms else None}
            for name, (ms, calls) in ranked[:top]
        ],
    }
    print(
        f"[bench] profile N={n}: graph {profile['graph_ms_per_step']:.3f} ms/step, kernels "
        f"{kernel_ms:.3f} ms/step in {profile['launches_per_step']:.0f} launches",
        flush=True,
    )
    return profile


# -------------------------------------------------------------------------------------- the report


def add_ratios(results: dict) -> None:
    """vs_raw (row / mjwarp_step at the same N) and x MuJoCo C (1 core, all cores) for every row."""
    raw = {
        r["num_envs"]: r["env_steps_per_s"] for r in results["rows"] if r["measurement"] == RAW and r["env_steps_per_s"]
    }
    mjc = {"1": None, "all": None}
    for r in results["mujoco_c"]:
        if r.get("env_steps_per_s"):
            mjc["1" if r["threads"] == 1 else "all"] = r["env_steps_per_s"]
    for r in results["rows"]:
        rate = r["env_steps_per_s"]
        base = raw.get(r["num_envs"])
        r["vs_raw"] = rate / base if rate and base else None
        r["x_mujoco_c_1core"] = rate / mjc["1"] if rate and mjc["1"] else None
        r["x_mujoco_c_all"] = rate / mjc["all"] if rate and mjc["all"] else None
        for key in ("mem_bytes", "array_bytes"):
            value = r.get(key)
            r[key.replace("bytes", "per_env_bytes")] = value / r["num_envs"] if value is not None else None


def containment(results: dict) -> list[dict]:
    """For every N and every (outer, inner) of CONTAINS with both rows timed interleaved: the outer / inner
    throughput ratio of each repeat (the two layers ran back to back in it), their median, the noise allowed
    (3 median absolute deviations of those ratios + 2 %) and whether the outer layer is faster beyond it."""
    by = {(r["num_envs"], r["measurement"]): r for r in results["rows"] if r.get("env_steps_per_s")}
    checks = []
    for n in sorted({n for n, _ in by}):
        for outer, inner in CONTAINS:
            o, i = by.get((n, outer)), by.get((n, inner))
            if not (o and i and o.get("interleaved") and i.get("interleaved")):
                continue
            ratios = [t_inner / t_outer for t_outer, t_inner in zip(o["seconds"], i["seconds"], strict=True)]
            ratio = statistics.median(ratios)
            noise = 3.0 * statistics.median([abs(x - ratio) for x in ratios]) + 0.02
            checks.append(
                {"num_envs": n, "outer": outer, "inner": inner, "ratio": ratio, "ratios": ratios, "noise": noise,
                 "violated": ratio > 1.0 + noise}
            )  # fmt: skip
    return checks


def _fmt(value, spec: str = ".3g", none: str = "-") -> str:
    return none if value is None else format(value, spec)


def _fmt_bytes(value) -> str:
    if value is None:
        return "-"
    for unit, scale in (("MB", 1e6), ("kB", 1e3)):
        if abs(value) >= scale:
            return f"{value / scale:.3g} {unit}"
    return f"{value:.0f} B"


def write_markdown(results: dict, path: Path) -> None:
    meta = results["meta"]
    v = meta["versions"]
    lines = [
        f"# Throughput on {meta['device_name']} ({meta['device']})",
        "",
        f"`{meta['command']}`",
        "",
        f"{meta['timestamp']}, git {(meta['git'].get('commit') or '?')[:12]}"
        f"{' (dirty)' if meta['git'].get('dirty') else ''}. CPU: {meta['cpu']}, {meta['cpu_cores']} cores. "
        f"warp {v['warp-lang']}, newton {v['newton']}, mujoco {v['mujoco']}, mujoco_warp {v['mujoco-warp']}, "
        f"torch {v['torch']}, rsl-rl {v['rsl-rl-lib']}, Python {v['python']}.",
    ]
    if "cuda" in meta:
        c = meta["cuda"]
        lines += [
            "",
            f"GPU: {c['torch_device_name']}, CUDA driver {c['driver_version']}, torch CUDA {c['torch_cuda']}, "
            f"{_fmt_bytes(c['memory_total_bytes'])}. nvidia-smi: {c['nvidia_smi'] or 'not available'}.",
        ]
    s = meta["settings"]
    lines += [
        "",
        f"Solver options: `{json.dumps(s['solver_options'])}` -> {json.dumps(results.get('resolved_options', {}))}. "
        f"One env-step = one control step = {results.get('substeps', 10)} physics steps of 1 ms. Median of "
        f"{s['repeats']} repeats of {s['steps']} control steps after {s['warmup']} warm-up steps; "
        f"{s['actions']} actions; graphs {'on' if s['use_graph'] else 'off'}.",
        "",
        "## Throughput",
        "",
        "| N | measurement | env-steps/s | spread | substeps/s | ms/step | vs raw | x MuJoCo C 1 core | "
        "x MuJoCo C all cores | mem/env | arrays/env |",
        "|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in results["rows"]:
        if r["error"]:
            lines.append(f"| {r['num_envs']} | {r['label']} | failed: {r['error']} | | | | | | | | |")
            continue
        spread = f"{100 * r['spread']:.0f} %" if r.get("spread") is not None else "-"
        lines.append(
            f"| {r['num_envs']} | {r['label']} | {_fmt(r['env_steps_per_s'])} | {spread} | "
            f"{_fmt(r['substeps_per_s'])} | "
            f"{_fmt(r['ms_per_step'])} | {_fmt(r['vs_raw'], '.2f')} | {_fmt(r['x_mujoco_c_1core'], '.3g')} | "
            f"{_fmt(r['x_mujoco_c_all'], '.3g')} | {_fmt_bytes(r.get('mem_per_env_bytes'))} | "
            f"{_fmt_bytes(r.get('array_per_env_bytes'))} |"
        )
    methods = sorted({r["mem_method"] for r in results["rows"] if r.get("mem_bytes") is not None})
    lines += [
        "",
        "All rows of one N time the same env: the physics rows step its own solver (same model, options and "
        "world states). ms/step: one control step of all N envs. vs raw: this row's env-steps/s over "
        "`mujoco_warp.step only` at the same N (the env/raw ratio is the `HopEnv.step` row). x MuJoCo C: over "
        "the MuJoCo C rows below. mem/env: "
        + ("; ".join(methods) or "-")
        + (" (on the CPU the first N also pays for loading the kernel modules)" if meta["device"] == "cpu" else "")
        + ". arrays/env: bytes of the Warp arrays the layer holds (model, data, states, env buffers). spread: "
        "(slowest - fastest) / median repeat. The five layers are timed interleaved: in every repeat each runs "
        "once, in an order rotated from repeat to repeat, so all see the same stretch of the rollout.",
    ]
    checks = results.get("containment") or []
    if checks:
        lines += [
            "",
            "## Nested layers (an outer layer does the inner one's work and more)",
            "",
            "| N | outer | inner | outer / inner throughput (median of repeats) | noise allowed | faster beyond it? |",
            "|---:|---|---|---:|---:|---|",
        ]
        for c in checks:
            lines.append(
                f"| {c['num_envs']} | {MEASUREMENTS[c['outer']]} | {MEASUREMENTS[c['inner']]} | {c['ratio']:.3f} | "
                f"{100 * c['noise']:.0f} % | {'**yes: a timing artefact**' if c['violated'] else 'no'} |"
            )
    train = [r for r in results["rows"] if r["measurement"] == "train" and not r["error"]]
    if train:
        lines += [
            "",
            "## PPO iteration (target: update <= 30 % of the iteration)",
            "",
            "| N | samples/iteration | iteration s | collect s | update s | update share | env-steps/s |",
            "|---:|---:|---:|---:|---:|---:|---:|",
        ]
        for r in train:
            lines.append(
                f"| {r['num_envs']} | {r['num_envs'] * r['steps']} | {r['iteration_s']:.3f} | {r['collect_s']:.3f} | "
                f"{r['update_s']:.3f} | {100 * r['update_fraction']:.0f} % | {r['env_steps_per_s']:.3g} |"
            )
    if results["mujoco_c"]:
        lines += [
            "",
            "## MuJoCo C (the paper's engine), same model, `mujoco.rollout`",
            "",
            "| threads | rollouts | env-steps/s | substeps/s |",
            "|---|---:|---:|---:|",
        ]
        for r in results["mujoco_c"]:
            if r["error"]:
                lines.append(f"| {r['label']} | | failed: {r['error']} | |")
            else:
                lines.append(
                    f"| {r['label']} | {r['batch']} | {r['env_steps_per_s']:.3g} | {r['substeps_per_s']:.3g} |"
                )
        lines += [
            "",
            "Physics only: each rollout starts from a world state of the GPU env and keeps its applied body "
            "wrench, as the raw mujoco_warp row does; no motor model, rewards or Python env.",
        ]
    if results["sweep"]:
        lines += [
            "",
            f"## Solver option sweep at N = {results['sweep'][0]['num_envs']}",
            "",
            "| options | resolved | HopEnv.step env-steps/s | mujoco_warp.step env-steps/s | env/raw | "
            "worlds at iteration limit | at line-search limit | non-finite resets | build + compile s |",
            "|---|---|---:|---:|---:|---:|---:|---:|---:|",
        ]
        for r in results["sweep"]:
            opts = f"`{json.dumps(r['options'])}`"
            if r["error"]:
                lines.append(f"| {opts} | | failed: {r['error']} | | | | | | |")
                continue
            ro = r["resolved_options"]
            resolved = f"{ro['solver']} {ro['iterations']}/{ro['ls_iterations']} it, {ro['cone']}, {ro['integrator']}"
            lines.append(
                f"| {opts} | {resolved} | {r['env_steps_per_s']:.3g} | {r['raw_env_steps_per_s']:.3g} | "
                f"{r['env_over_raw']:.2f} | {100 * r['iteration_limit_worlds']:.0f} % | "
                f"{100 * r['ls_iteration_limit_worlds']:.0f} % | {r['nonfinite_resets']} | {r['build_s']:.1f} |"
            )
        lines += [
            "",
            "At iteration limit: share of worlds whose constraint solver (line search) stopped at its iteration "
            "limit at least once during the raw run, from mujoco_warp's overflow bits (its per-world warning "
            "prints are switched off for option sets that set iterations). Throughput only: check the physics "
            "(tests/test_sim.py) before adopting an option set.",
        ]
    prof = results.get("profile")
    if prof:
        lines += ["", f"## Kernel profile of one eager env step, N = {prof['num_envs']}", ""]
        if prof["error"]:
            lines.append(prof["error"])
        else:
            lines += [
                f"Graph replay {prof['graph_ms_per_step']:.3f} ms/step; kernels (eager) "
                f"{prof['kernel_ms_per_step']:.3f} ms/step in {prof['launches_per_step']:.0f} launches of "
                f"{prof['distinct_kernels']} kernels.",
                "",
                "| kernel | calls/step | ms/step | share |",
                "|---|---:|---:|---:|",
            ]
            for k in prof["top"]:
                lines.append(
                    f"| `{k['name'][:90]}` | {k['calls_per_step']:.0f} | {k['ms_per_step']:.4f} | "
                    f"{100 * (k['share'] or 0):.1f} % |"
                )
    path.write_text("\n".join(lines) + "\n")


def write_plot(results: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.5, 5.0))
    for m, label in MEASUREMENTS.items():
        pts = sorted(
            (r["num_envs"], r["env_steps_per_s"])
            for r in results["rows"]
            if r["measurement"] == m and r["env_steps_per_s"]
        )
        if pts:
            ax.plot(*zip(*pts, strict=True), marker="o", label=label)
    for r, style in zip(results["mujoco_c"], (":", "--"), strict=False):
        if r.get("env_steps_per_s"):
            ax.axhline(r["env_steps_per_s"], color="k", linestyle=style, label=f"MuJoCo C, {r['label']}")
    ax.set_xscale("log", base=2)
    ax.set_yscale("log")
    ax.set_xlabel("envs N")
    ax.set_ylabel("env-steps/s (1 env-step = 10 physics steps of 1 ms)")
    ax.set_title(f"hopnewton throughput, {results['meta']['device_name']}")
    ax.grid(True, which="both", alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=8)
    else:
        ax.text(0.5, 0.5, "no successful measurement", transform=ax.transAxes, ha="center")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def failures(results: dict) -> list[str]:
    """One line per failed measurement of ``results`` (a profile skipped on the CPU is not a failure)."""
    out = [f"N={r['num_envs']} {r['measurement']}: {r['error']}" for r in results["rows"] if r["error"]]
    out += [f"MuJoCo C {r['label']}: {r['error']}" for r in results["mujoco_c"] if r.get("error")]
    out += [f"sweep {json.dumps(r['options'])}: {r['error']}" for r in results["sweep"] if r.get("error")]
    prof = results.get("profile")
    if prof and prof.get("error") and not prof.get("skipped"):
        out.append(f"profile: {prof['error']}")
    return out


def save(results: dict, out_dir: Path, final: bool = False) -> None:
    out_dir.mkdir(parents=True, exist_ok=True)
    add_ratios(results)
    results["containment"] = containment(results)
    (out_dir / "benchmark.json").write_text(json.dumps(results, indent=2, default=str) + "\n")
    if final:
        write_markdown(results, out_dir / "benchmark.md")
        write_plot(results, out_dir / "throughput.png")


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
                from hopnewton.sim import SimConfig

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


# ---------------------------------------------------------------------------------------------- CLI


def _json_arg(text: str, what: str):
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise BenchmarkError(f"{what} is not valid JSON ({exc.msg} at column {exc.colno}): {text}") from None


def _join(values) -> str:
    return " ".join(map(str, values))


def parse_args(argv: list[str] | None = None) -> BenchConfig:
    argv = list(sys.argv[1:] if argv is None else argv)
    p = ArgumentParser(
        description="Throughput of the hopper stack on one device, from raw mujoco_warp to a PPO iteration, "
        "against MuJoCo C on the same machine.",
    )
    p.add_argument("--device", default=None, help="cpu or cuda:K (default: cuda:0 when available)")
    p.add_argument(
        "--num-envs",
        type=int,
        nargs="+",
        default=None,
        help=f"numbers of envs (default CUDA {_join(CUDA_NUM_ENVS)}; CPU {_join(CPU_NUM_ENVS)}, "
        f"--quick {_join(QUICK_CPU_NUM_ENVS)})",
    )
    p.add_argument("--steps", type=int, default=None, help="control steps per timed repeat (default 50; --quick 5)")
    p.add_argument("--repeats", type=int, default=None, help="timed repeats, median reported (default 5; --quick 2)")
    p.add_argument(
        "--warmup", type=int, default=None, help="untimed steps before each measurement (default 5; --quick 1)"
    )
    p.add_argument("--train-iterations", type=int, default=None, help="timed PPO iterations (default 3; --quick 1)")
    p.add_argument("--quick", action="store_true", help="smoke run: few steps, repeats and iterations")
    p.add_argument("--task", default="hop_forward")
    p.add_argument(
        "--solver-options",
        default="{}",
        metavar="JSON",
        help='SolverMuJoCo options for every main-table measurement, e.g. \'{"iterations": 1, "ls_iterations": 4}\'',
    )
    p.add_argument(
        "--sweep-options",
        action="store_true",
        help="also time a few solver option sets at one N (each set as is, not merged with --solver-options)",
    )
    p.add_argument("--sweep-num-envs", type=int, default=None, help="N of the sweep (default 4096 CUDA, 64 CPU)")
    p.add_argument(
        "--sweep-sets", default=None, metavar="JSON", help="JSON list of option objects replacing the default sets"
    )
    p.add_argument("--profile", action="store_true", help="per-kernel times of one env step (CUDA)")
    p.add_argument("--profile-num-envs", type=int, default=4096)
    p.add_argument("--actions", choices=("random", "zero"), default="random")
    p.add_argument("--no-graph", action="store_true", help="eager launches instead of graph replay")
    p.add_argument("--skip", nargs="*", default=[], choices=list(GROUPS), help="groups to leave out")
    p.add_argument("--mujoco-c-batch", type=int, default=None, help="MuJoCo C rollouts (default 128; --quick 16)")
    p.add_argument("--mujoco-c-threads", type=int, default=0, help="threads of the all-cores row (0: every core)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--out", type=Path, default=None, help="output folder (default: a new out/benchmarks/<device-name>/<time>/)"
    )
    p.add_argument("--overwrite", action="store_true", help="write into --out even if it is not empty")
    a = p.parse_args(argv)

    from hopnewton.limits import ResourceError, check_num_envs
    from hopnewton.train import default_device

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
    from hopnewton.cli import run_cli
    from hopnewton.outputs import OutputError, check_output_dir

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
