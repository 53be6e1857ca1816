"""``scripts/evaluate.py --compare``: several policies (checkpoints, baselines or saved metrics.json) evaluated at
the same command, the comparison table and figures."""

from __future__ import annotations

import json
import re
from dataclasses import replace
from pathlib import Path

from hopnewton.eval.evaluate import evaluate
from hopnewton.eval.figures import FIGURES, fig_pitch_comparison, fig_power_comparison
from hopnewton.eval.metrics import fmt_summary
from hopnewton.eval.policies import PolicySource, resolve_policy
from hopnewton.eval.rollout import Trajectory
from hopnewton.eval.settings import EvalArgs, EvalError, check_args
from hopnewton.util.cli import first_line


def _slug(label: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", label).strip("_") or "policy"


def _load_result(path: Path) -> tuple[dict, Trajectory | None]:
    metrics_path = path / "metrics.json" if path.is_dir() else path
    try:
        metrics = json.loads(metrics_path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise EvalError(f"cannot read {metrics_path}: {first_line(exc)}") from None
    if "mean_power_w" not in metrics:
        raise EvalError(f"{metrics_path} is not an evaluation metrics.json (no mean_power_w)")
    npz = metrics_path.parent / "trajectory.npz"
    return metrics, Trajectory.load(npz) if npz.is_file() else None


def comparison_table(results: list[tuple[str, dict]]) -> str:
    """The paper's power comparison as Markdown; reductions are of the first (reference) policy vs each row."""
    ref_label, ref = results[0]
    p_ref = ref["mean_power_w"]["mean"]
    lines = [
        f"| policy | mean power [W] | P_flight [W] | P_stance [W] | reduction by {ref_label} [%] | "
        "v_x RMS error [m/s] | apex error [m] | hop freq [Hz] | CoT | falls | envs x s |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for label, m in results:
        p = m["mean_power_w"]["mean"]
        if label == ref_label and m is ref:
            red = "(reference)"
        elif p is None or p_ref is None or p <= 0:
            red = "-"
        else:
            red = f"{100 * (p - p_ref) / p:.0f}"
        falls = m["falls"]["per_env"]
        lines.append(
            f"| {label} | {fmt_summary(m['mean_power_w'], 2)} | {fmt_summary(m['mean_power_flight_w'], 2)} | "
            f"{fmt_summary(m['mean_power_stance_w'], 2)} | {red} | {fmt_summary(m['vx_rms_error'], 3)} | "
            f"{fmt_summary(m['apex_height_error'], 3)} | {fmt_summary(m['hop_frequency_hz'], 2)} | "
            f"{fmt_summary(m['cost_of_transport'], 2)} | {int(sum(falls))} | "
            f"{m['settings']['num_envs']} x {m['settings']['duration_s']:g} |"
        )
    return "\n".join(lines) + "\n"


def compare(args: EvalArgs) -> str:
    """Evaluate (or load) every item of ``args.compare`` with the same settings; table and figures in ``args.out``."""
    check_args(args)
    out = Path(args.out)
    # every item is read or resolved before anything is evaluated or written: a typo in the last one costs nothing
    items: list[tuple[Path, tuple[dict, Trajectory | None] | None, PolicySource | None]] = []
    for item in args.compare:
        path = Path(item)
        is_result = (path.is_file() and path.suffix == ".json") or (path.is_dir() and (path / "metrics.json").is_file())
        items.append((path, _load_result(path), None) if is_result else (path, None, resolve_policy(item, args.task)))
    out.mkdir(parents=True, exist_ok=True)
    runs: list[tuple[str, dict, Trajectory | None]] = []
    used: set[str] = set()
    for _path, loaded, source in items:
        if loaded is not None:
            metrics, traj = loaded
            label = metrics["policy"]["label"]
        else:
            label = source.label
            sub = out / _slug(label)
            k = 2
            while sub.name in used:
                sub, k = out / f"{_slug(label)}_{k}", k + 1
            used.add(sub.name)
            metrics = evaluate(replace(args, out=sub, compare=[], checkpoint=None, policy=None), source)
            traj = metrics.pop("_trajectory")
        runs.append((label, metrics, traj))
    table = comparison_table([(label, m) for label, m, _ in runs])
    header = (
        f"Power comparison: v_x,cmd {runs[0][1]['command']['vx']} m/s, z_tgt {runs[0][1]['command']['z']} m, "
        f"{runs[0][1]['settings']['num_envs']} envs x {runs[0][1]['settings']['duration_s']:g} s, first "
        f"{100 * args.transient_fraction:.0f} % discarded; mean ± 95 % CI over envs; reduction = "
        "(P_row - P_ref) / P_row.\n\n"
    )
    (out / "comparison.md").write_text(header + table)
    with_traj = [(label, m, t) for label, m, t in runs if t is not None]
    if args.figures and with_traj:
        fig_power_comparison(with_traj, out / FIGURES["power_comparison"])
        fig_pitch_comparison(with_traj, out / FIGURES["pitch_phase_comparison"])
    return header + table
