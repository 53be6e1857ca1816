"""The run's record (host, versions, git), the ratios between rows, the nested-layer check, and the Markdown,
JSON and plot it writes."""

from __future__ import annotations

import dataclasses
import json
import os
import platform
import re
import statistics
import subprocess
import time
from pathlib import Path

from hopnewton.tools.benchmark.config import MEASUREMENTS, RAW, BenchConfig
from hopnewton.tools.benchmark.measure import CONTAINS
from hopnewton.util import host


def _slug(text: str) -> str:
    return re.sub(r"[^a-z0-9]+", "-", text.lower()).strip("-") or "device"


def device_name(device: str) -> str:
    """A short name for the output folder: "cpu", or the GPU's name (:func:`hopnewton.util.host.device_name`) as a
    slug (e.g. "nvidia-h100-80gb-hbm3")."""
    import warp as wp

    if not wp.get_device(device).is_cuda:
        return "cpu"
    return _slug(host.device_name(device))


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
    commit, dirty = host.commit_state()
    meta = {
        "timestamp": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "command": "python scripts/benchmark.py " + " ".join(cfg.argv),
        "device": cfg.device,
        "device_name": dev.name,
        "versions": versions,
        "platform": platform.platform(),
        "cpu": _cpu_model(),
        "cpu_cores": _num_cores(),
        "git": {"commit": commit, "dirty": dirty},
        "settings": {
            k: (str(v) if isinstance(v, Path) else v)
            for k, v in dataclasses.asdict(cfg).items()
            if k not in ("argv", "out_dir")
        },
    }
    if dev.is_cuda:
        driver = wp.get_cuda_driver_version()
        meta["cuda"] = {
            "torch_device_name": host.device_name(cfg.device),
            "driver_version": ".".join(str(x) for x in driver) if isinstance(driver, tuple) else driver,
            "torch_cuda": torch.version.cuda,
            "warp_toolkit": wp.get_cuda_toolkit_version(),
            "memory_total_bytes": dev.total_memory,
            "sm_count": torch.cuda.get_device_properties(torch.device(cfg.device)).multi_processor_count,
            "mempool_enabled": wp.is_mempool_enabled(dev),
            "nvidia_smi": _nvidia_smi(),
        }
    return meta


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
