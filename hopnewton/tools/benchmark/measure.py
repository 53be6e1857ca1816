"""The measurements of one N: every layer of the env step timed interleaved, the PPO iteration, the solver-option
sweep and the kernel profile."""

from __future__ import annotations

import contextlib
import copy
import gc
import io
import os
import statistics
import tempfile
import time
import traceback
from collections.abc import Callable

from hopnewton.tools.benchmark.config import GROUPS, MEASUREMENTS, RAW, BenchConfig
from hopnewton.util.cli import first_line


def _error_text(exc: BaseException) -> str:
    return first_line(exc, 300).rstrip(": ")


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


def _make_env(cfg: BenchConfig, num_envs: int, solver_options: dict):
    import tasks
    from hopnewton.env.env import HopEnv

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

    from hopnewton.physics.graph import CapturedStep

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


def _measure_train(env, ppo_cfg: dict, cfg: BenchConfig) -> dict:
    """Run rsl-rl's own learn loop for 1 + train_iterations iterations; collect/update times per iteration."""
    import torch

    from hopnewton.rl.runner import TimingRunner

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
