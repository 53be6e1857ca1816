"""The tables of docs/RESULTS.md, each from the evaluations of a reproduce run, with the paper's numbers and the
targets beside ours. ``hopnewton.tools.reproduce.report`` writes them into the report."""

from __future__ import annotations

import csv
import json
from pathlib import Path

from hopnewton.eval.grid import APEX_TOL, VX_TOL
from hopnewton.eval.settings import MIN_HOP_HZ
from hopnewton.tools.reproduce.plan import FULL, PAPER_HEADLINE, ROBUSTNESS, STEP, evaluations, flags

PAPER = {"power_w": 3.32, "naive_power_w": 18.59, "no_eff_power_w": 12.7, "naive_reduction": 82, "no_eff_reduction": 73}


TARGETS = {
    "power_w": 2.0,
    "vx_tol": VX_TOL,
    "apex_tol": APEX_TOL,
    "settle_s": 2.0,
    "drift_per_5m": 0.1,
    "train_s": 600,
}
"""The recipe issue's targets (below the paper's 3.32 W, aiming at 1.5 W; each training within 10 min, aiming at 5)."""


PULSE_RATIO = 2.0
"""Power counts as pulsed into stance when the mean stance power exceeds this multiple of the flight power."""


def read_json(path: Path) -> dict | None:
    return json.loads(path.read_text()) if path.is_file() else None


def _mean(metrics: dict | None, key: str):
    if metrics is None or key not in metrics:
        return None
    value = metrics[key]
    return value.get("mean") if isinstance(value, dict) else value


def _fmt(x, digits: int = 2, unit: str = "") -> str:
    return "-" if x is None else f"{x:.{digits}f}{unit}"


def _ci(metrics: dict | None, key: str, digits: int = 2) -> str:
    if metrics is None or key not in metrics or metrics[key]["mean"] is None:
        return "-"
    s = metrics[key]
    lo, hi = s["ci95"]
    return f"{s['mean']:.{digits}f} [{lo:.{digits}f}, {hi:.{digits}f}]" if s["n"] > 1 else f"{s['mean']:.{digits}f}"


def _falls(metrics: dict | None) -> int | None:
    return None if metrics is None else int(sum(metrics["falls"]["per_env"]))


def _ok(flag: bool | None) -> str:
    return "-" if flag is None else ("met" if flag else "**not met**")


class Run:
    """One task's worker output."""

    def __init__(self, out: Path, task: str):
        self.task = task
        self.dir = out / "tasks" / task
        self.status = read_json(self.dir / "status.json") or {}
        self.run_dir = out / self.status["run_dir"] if self.status.get("run_dir") else None
        self.record = read_json(self.run_dir / "record.json") if self.run_dir else None
        self.config = read_json(self.run_dir / "config.json") if self.run_dir else None

    def eval(self, name: str) -> dict | None:
        return read_json(self.dir / "eval" / name / "metrics.json")

    def eval_dir(self, name: str) -> Path:
        return self.dir / "eval" / name

    def checkpoint(self) -> Path | None:
        from hopnewton.rl.checkpoints import final_checkpoint

        return final_checkpoint(self.run_dir) if self.run_dir else None

    def model_path(self) -> str:
        ckpt = self.checkpoint()
        return f"models/{self.task}/{ckpt.name}" if ckpt else f"models/{self.task}/-"

    def progress(self) -> list[dict]:
        return read_progress(self.run_dir / "progress.csv") if self.run_dir else []


def read_progress(path: Path) -> list[dict]:
    """A run's progress.csv as one dict per iteration (floats; None where a column is empty); [] if missing."""
    if not path.is_file():
        return []
    with path.open() as f:
        return [{k: float(v) if v not in ("", "None") else None for k, v in row.items()} for row in csv.DictReader(f)]


def stopped_early(run: Run) -> bool:
    """The run ended before its iteration budget (its time limit fired)."""
    budget = run.record.get("max_iterations", (run.config or {}).get("max_iterations"))
    return bool(run.record.get("stopped_by_time_limit")) or (budget is not None and run.record["iterations"] < budget)


def _eval_cmd(run: Run, name: str) -> str:
    """The evaluate.py command of evaluation ``name``, on the committed checkpoint and the device it ran on."""
    fields = evaluations(run.task, FULL, Path(run.model_path()))[name]
    args = flags({k: v for k, v in fields.items() if k != "progress"})
    device = (read_json(run.dir.parent.parent / "reproduce.json") or {}).get("device", "cpu")
    return "python scripts/evaluate.py " + " ".join([*args, "--device", device])


def training_table(runs: dict[str, Run]) -> list[str]:
    lines = [
        "| task | command | device | envs | iterations | env-steps | wall-clock [s] | seed | commit |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for task, run in runs.items():
        r = run.record
        if r is None:
            lines.append(f"| {task} | (no record) | | | | | | | |")
            continue
        lines.append(
            f"| {task} | `{r['command']}` | {r['device_name']} | {r['num_envs']} | "
            f"{r['iterations']} | {r['env_steps'] / 1e6:.1f}M | {r['wall_clock_s']:.0f} | {r['seed']} | "
            f"`{r['commit'][:12]}` |"
        )
    return lines


def headline_table(m: dict | None, paper_power: str = f"{PAPER['power_w']}") -> list[str]:
    p_flight, p_stance = _mean(m, "mean_power_flight_w"), _mean(m, "mean_power_stance_w")
    vx_cmd, z_tgt = PAPER_HEADLINE
    return [
        "| | paper (MuJoCo + SB3) | hopnewton, mean [95 % CI over envs] |",
        "|---|---|---|",
        f"| mean electrical power [W] | {paper_power} | **{_ci(m, 'mean_power_w')}** |",
        f"| power in flight / in stance [W] | pulsed into stance (Fig. 5) | {_fmt(p_flight)} / {_fmt(p_stance)} |",
        f"| forward velocity [m/s] (cmd {vx_cmd:g}) | converges to 1.5 (Fig. 3) | {_ci(m, 'vx_mean')} |",
        f"| apex height [m] (target {z_tgt:g}) | ~0.05 below the target | {_ci(m, 'apex_height_mean', 3)} |",
        f"| apex error [m] | ~0.05 | {_ci(m, 'apex_height_error', 3)} |",
        f"| hop frequency [Hz] / stance fraction | - | {_ci(m, 'hop_frequency_hz')} / "
        f"{_fmt(_mean(m, 'stance_fraction'))} |",
        f"| lateral drift per 5 m [m] / heading change [rad] | - | {_ci(m, 'drift_per_5m', 3)} / "
        f"{_ci(m, 'heading_change_rad', 3)} |",
        f"| cost of transport | - | {_ci(m, 'cost_of_transport')} |",
        f"| falls (envs x s) | - | {_falls(m)} ({m['settings']['num_envs']} x {m['settings']['duration_s']:g})"
        if m
        else "| falls | - | - |",
    ]


def _grid_size(m: dict | None) -> str:
    if not m or not m.get("grid"):
        return "-"
    return f"{m['grid']['trials']} envs per cell x {m['settings']['duration_s']:g} s"


def grid_cells(m: dict | None) -> list[dict]:
    return (m or {}).get("grid_summary", {}).get("cells", [])


def grid_table(m: dict | None) -> list[str]:
    lines = [
        "| v_x,cmd [m/s] | z_tgt [m] | power [W] | v_x [m/s] | |v_x - cmd| [m/s] | apex error [m] | hops [Hz] | "
        "falls | drift per 5 m [m] | all targets |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for c in grid_cells(m):
        lines.append(
            f"| {c['vx_cmd']:g} | {c['z_tgt']:g} | {_fmt(c.get('mean_power_w'))} | {_fmt(c.get('vx_mean'))} | "
            f"{_fmt(c.get('vx_abs_error'), 3)} | {_fmt(c.get('apex_height_error'), 3)} | "
            f"{_fmt(c.get('hop_frequency_hz'))} | {c.get('falls')} | {_fmt(c.get('drift_per_5m'), 3)} | "
            f"{'yes' if c.get('ok') else 'no'} |"
        )
    return lines


def robustness_table(run: Run) -> list[str]:
    lines = [
        "| change | command | power [W] | v_x [m/s] | apex error [m] | hops [Hz] | falls |",
        "|---|---|---|---|---|---|---|",
    ]
    for name in ("headline", *ROBUSTNESS):
        m = run.eval(name)
        extra = " ".join(flags(ROBUSTNESS.get(name, {}))) or "none"
        lines.append(
            f"| {extra} | `{_eval_cmd(run, name).replace('python scripts/evaluate.py ', '')}` | "
            f"{_ci(m, 'mean_power_w')} | {_ci(m, 'vx_mean')} | {_ci(m, 'apex_height_error', 3)} | "
            f"{_ci(m, 'hop_frequency_hz')} | {_falls(m)} |"
        )
    return lines


def sweep_table(m: dict | None) -> list[str]:
    lines = [
        "| v_x,cmd [m/s] | v_x mean [m/s] | v_x RMS error [m/s] | power [W] | apex [m] (error) | falls |",
        "|---|---|---|---|---|---|",
    ]
    for v, s in ((m or {}).get("sweep") or {}).items():
        lines.append(
            f"| {v} | {_fmt(_mean(s, 'vx_mean'))} | {_fmt(_mean(s, 'vx_rms_error'))} | "
            f"{_fmt(_mean(s, 'mean_power_w'))} | {_fmt(_mean(s, 'apex_height_mean'), 3)} "
            f"({_fmt(_mean(s, 'apex_height_error'), 3)}) | {_falls(s)} |"
        )
    return lines


def reduction(p_ours, p_other) -> float | None:
    return None if p_ours is None or not p_other else 100.0 * (p_other - p_ours) / p_other


def ablation_table(runs: dict[str, Run], hover: dict | None) -> list[str]:
    ours = _mean(runs["hop_forward"].eval("headline"), "mean_power_w") if "hop_forward" in runs else None
    paper = {
        "hop_forward": f"{PAPER['power_w']} W",
        "hop_forward_naive": f"{PAPER['naive_power_w']} W, hover-hopping, {PAPER['naive_reduction']} %",
        "hop_forward_no_eff": f"{PAPER['no_eff_power_w']} W, high-loss hopping, {PAPER['no_eff_reduction']} %",
        "hop_forward_no_phase": "dispersed pitch limit cycle (Fig. 7), no power given",
        "hover": f"- (its {PAPER['naive_power_w']} W 'hovering baseline' is the naive ablation's flight)",
    }
    lines = [
        "| policy | mean power [W] | flight / stance [W] | reduction by ours | v_x [m/s] | apex error [m] | "
        "hops [Hz] | stance fraction | falls | paper |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    rows = [(t, runs[t].eval("headline")) for t in runs if t != "hop_in_place"] + [("hover", hover)]
    for name, m in rows:
        p = _mean(m, "mean_power_w")
        red = "-" if name == "hop_forward" else _fmt(reduction(ours, p), 0, " %")
        lines.append(
            f"| {name} | {_ci(m, 'mean_power_w')} | {_fmt(_mean(m, 'mean_power_flight_w'))} / "
            f"{_fmt(_mean(m, 'mean_power_stance_w'))} | {red} | {_ci(m, 'vx_mean')} | "
            f"{_ci(m, 'apex_height_error', 3)} | {_ci(m, 'hop_frequency_hz')} | {_fmt(_mean(m, 'stance_fraction'))} | "
            f"{_falls(m)} | {paper.get(name, '-')} |"
        )
    return lines


def targets(runs: dict[str, Run]) -> list[str]:
    """The recipe's targets, each met or not, read from the metrics."""
    fwd = runs.get("hop_forward")
    m = fwd.eval("headline") if fwd else None
    rows = []

    def add(what, value, ok):
        rows.append(f"| {what} | {value} | {_ok(ok)} |")

    p, vx, apex = _mean(m, "mean_power_w"), _mean(m, "vx_mean"), _mean(m, "apex_height_error")
    add(
        f"headline power <= {TARGETS['power_w']:g} W (the paper {PAPER['power_w']:g} W; aim 1.5 W)",
        _fmt(p, 2, " W"),
        None if p is None else p <= TARGETS["power_w"],
    )
    vx_cmd = PAPER_HEADLINE[0]
    add(
        f"headline v_x within {TARGETS['vx_tol']} m/s of {vx_cmd}",
        _fmt(vx),
        None if vx is None else abs(vx - vx_cmd) <= TARGETS["vx_tol"],
    )
    add(
        f"headline apex error <= {TARGETS['apex_tol']:g} m",
        _fmt(apex, 3, " m"),
        None if apex is None else apex <= TARGETS["apex_tol"],
    )
    add("headline: no falls", _falls(m), None if m is None else _falls(m) == 0)
    pf, ps = _mean(m, "mean_power_flight_w"), _mean(m, "mean_power_stance_w")
    add(
        f"power pulsed into stance (stance > {PULSE_RATIO:g} x flight power)",
        f"{_fmt(pf)} / {_fmt(ps)} W",
        None if pf is None or ps is None else ps > PULSE_RATIO * pf,
    )
    cells = grid_cells(fwd.eval("grid") if fwd else None)
    if cells:
        met = sum(bool(c.get("ok")) for c in cells)
        add("command grid: every cell meets v_x, apex, no falls", f"{met} of {len(cells)} cells", met == len(cells))
    step = (fwd.eval("step") or {}).get("step") if fwd else None
    settle = _mean(step, "settle_time_s") if step else None
    add(
        f"command step {STEP[0]:g} -> {STEP[1]:g} m/s settles within {TARGETS['settle_s']:g} s",
        f"{_fmt(settle, 2, ' s')} ({sum(step['settled'])} of {len(step['settled'])} envs settle)" if step else "-",
        None if not step else settle is not None and settle <= TARGETS["settle_s"],
    )
    drift = _mean(m, "drift_per_5m")
    add(
        f"sideways drift <= {TARGETS['drift_per_5m']} m per 5 m",
        _fmt(drift, 3, " m"),
        None if drift is None else drift <= TARGETS["drift_per_5m"],
    )
    if fwd:
        falls = [_falls(fwd.eval(name)) for name in ROBUSTNESS]
        hops = [_mean(fwd.eval(name), "hop_frequency_hz") for name in ROBUSTNESS]
        ok = None
        if None not in falls and None not in hops:
            ok = all(f == 0 for f in falls) and all(h >= MIN_HOP_HZ for h in hops)
        add(f"robustness ({', '.join(ROBUSTNESS)}): hopping, no falls", f"falls {falls}", ok)
    for task, run in runs.items():
        if run.record:
            s = run.record["wall_clock_s"]
            full = not stopped_early(run)
            add(
                f"{task} trained its budget within {TARGETS['train_s'] / 60:g} min (aim 5)",
                f"{s:.0f} s",
                full and s <= TARGETS["train_s"],
            )
    return ["| target | measured | status |", "|---|---|---|", *rows]
