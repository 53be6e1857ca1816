"""Beyond the main table: the solver-option sweep at one N and the per-kernel profile of one env step (CUDA)."""

from __future__ import annotations

import json
import statistics
import time
import traceback

from hopnewton.tools.benchmark.config import RAW, BenchConfig
from hopnewton.tools.benchmark.measure import (
    _captured,
    _error_text,
    _iteration_limit_fractions,
    _make_actions,
    _make_env,
    _physics_steps,
    _release,
    _resolved_options,
    _sync,
    _time_steps,
    _warm_env,
)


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
