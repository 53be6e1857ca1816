"""RESULTS.md from one ``scripts/reproduce.py`` run: tables beside the paper's numbers, figures, the staged models.

Reads what the workers left in ``OUT/tasks/<task>/`` (status.json, the run's record.json and progress.csv, the
evaluations' metrics.json) and writes ``OUT/RESULTS.md``, ``OUT/figures/results/*.png`` and
``OUT/models/<task>/`` (final checkpoint, config.json, record.json, progress.csv, exported policy).
``update_repo`` copies those three into the checkout. Every number in RESULTS.md is read from those files,
and every table names the command that made it.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

from hopnewton import REPO_ROOT
from hopnewton.eval.grid import APEX_TOL, FAST_SPEED, SETTLE_TOL, SETTLE_WINDOW_S, VX_TOL, VX_TOL_FAST
from hopnewton.rl.checkpoints import latest
from hopnewton.tools.reproduce.plan import PAPER_HEADLINE, STEP
from hopnewton.tools.reproduce.tables import (
    Run,
    _ci,
    _eval_cmd,
    _grid_size,
    ablation_table,
    grid_table,
    headline_table,
    robustness_table,
    stopped_early,
    sweep_table,
    targets,
    training_table,
)

HEADLINE_FIGURES = ("kinematics.png", "power.png", "vertical_phase.png", "efficiency_map.png", "pitch_phase.png")
CURVES = (
    ("power_w", "electrical power [W]"),
    ("vx_error", "|v_x - v_x,cmd| [m/s]"),
    ("apex_error", "apex error [m]"),
    ("fell", "episodes ending in a fall"),
    ("vx_cmd_max", "curriculum: top of v_x,cmd [m/s]"),
)


# ---------------------------------------------------------------------------------------------- staging


def stage_models(out: Path, runs: dict[str, Run]) -> None:
    """``OUT/models/<task>/``: the final checkpoint and what made it, as committed under models/."""
    for task, run in runs.items():
        if run.run_dir is None:
            continue
        dest = out / "models" / task
        if dest.exists():
            shutil.rmtree(dest)
        dest.mkdir(parents=True)
        shutil.copy2(run.checkpoint(), dest)
        for name in ("config.json", "record.json", "progress.csv"):
            if (run.run_dir / name).is_file():
                shutil.copy2(run.run_dir / name, dest)
        shutil.copytree(run.run_dir / "exported", dest / "exported")


class ReportError(RuntimeError):
    """The run in OUT is not complete enough to replace the committed results."""


def check_complete(out: Path, tasks: tuple[str, ...]) -> None:
    """Every task trained its full budget and passed every evaluation, and its model is staged; else ReportError."""
    for task in tasks:
        run = Run(out, task)
        failed = [n for n, e in run.status.get("evaluations", {}).items() if e.get("rc") != 0]
        staged = out / "models" / task
        if run.status.get("stage") != "done" or failed or latest(staged) is None:
            raise ReportError(f"{task} is not finished in {out} (stage {run.status.get('stage')}, failed {failed})")
        if run.record and stopped_early(run):
            raise ReportError(f"{task} was stopped by its time limit: it is not the task's budget")


def update_repo(out: Path, tasks: tuple[str, ...], repo: Path = REPO_ROOT) -> None:
    """Copy OUT's RESULTS.md, figures and staged models into the checkout (replacing those of ``tasks``), only
    when the run is complete; each folder is copied beside its target first and then swapped in."""
    check_complete(out, tasks)

    def swap(src: Path, dest: Path) -> None:
        tmp = dest.with_name(dest.name + ".new")
        if tmp.exists():
            shutil.rmtree(tmp)
        shutil.copytree(src, tmp)
        if dest.exists():
            shutil.rmtree(dest)
        tmp.rename(dest)

    for task in tasks:
        swap(out / "models" / task, repo / "models" / task)
    swap(out / "figures" / "results", repo / "docs" / "figures" / "results")
    shutil.copy2(out / "RESULTS.md", repo / "docs" / "RESULTS.md")


# ---------------------------------------------------------------------------------------------- figures


def fig_wallclock(
    progress: dict[str, list[dict]],
    path: Path,
    title: str = "Training episodes (the env's per-episode metrics), all tasks side by side on one device",
) -> None:
    """The target metrics of the training episodes against wall-clock, one line per run ({label: progress rows})."""
    from hopnewton.eval.figures import _plt

    plt = _plt()
    fig, axes = plt.subplots(1, len(CURVES), figsize=(4.2 * len(CURVES), 3.4))
    for label, rows in progress.items():
        if not rows:
            continue
        t = [r["wall_s"] / 60 for r in rows]
        for ax, (key, _) in zip(axes, CURVES, strict=True):
            ax.plot(t, [float("nan") if r.get(key) is None else r[key] for r in rows], lw=1.2, label=label)
    for ax, (_, name) in zip(axes, CURVES, strict=True):
        ax.set_title(name, fontsize=10)
        ax.set_xlabel("training wall-clock [min]")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _copy_figure(src: Path, dest_dir: Path, name: str) -> str | None:
    if not src.is_file():
        return None
    dest_dir.mkdir(parents=True, exist_ok=True)
    shutil.copy2(src, dest_dir / name)
    return name


# ---------------------------------------------------------------------------------------------- tables


# ---------------------------------------------------------------------------------------------- the page


def write_report(out: Path, tasks: tuple[str, ...]) -> Path:
    """Compare, plot, stage the models and write OUT/RESULTS.md; returns its path."""
    from dataclasses import replace

    from hopnewton.eval.compare import compare
    from hopnewton.eval.settings import EvalArgs

    runs = {t: Run(out, t) for t in tasks}
    figs = out / "figures" / "results"
    figs.mkdir(parents=True, exist_ok=True)
    stage_models(out, runs)
    fig_wallclock({task: run.progress() for task, run in runs.items()}, figs / "training_wallclock.png")
    rep = json.loads((out / "reproduce.json").read_text()) if (out / "reproduce.json").is_file() else {}
    fwd = runs.get("hop_forward")
    hover = fwd.eval("hover") if fwd else None
    compare_items = [str(r.eval_dir("headline")) for t, r in runs.items() if t != "hop_in_place" and r.eval("headline")]
    if fwd and hover:
        compare_items.append(str(fwd.eval_dir("hover")))
    if len(compare_items) > 1:
        compare(replace(EvalArgs(), compare=compare_items, out=out / "compare", progress=False))
        for name in ("power_comparison.png", "pitch_phase_comparison.png"):
            _copy_figure(out / "compare" / name, figs, name)
    if fwd:
        for name in HEADLINE_FIGURES:
            _copy_figure(fwd.eval_dir("headline") / name, figs, name)
        _copy_figure(fwd.eval_dir("grid") / "grid.png", figs, "grid.png")
        _copy_figure(fwd.eval_dir("step") / "step.png", figs, "step.png")
        _copy_figure(fwd.eval_dir("sweep") / "tracking.png", figs, "tracking.png")
    if "hop_in_place" in runs:
        _copy_figure(runs["hop_in_place"].eval_dir("grid") / "grid.png", figs, "grid_in_place.png")

    commands = [" ".join(["python scripts/reproduce.py", *r["argv"]]) for r in rep.get("runs", [])]
    lines = [
        "# Results: the recipe against the paper",
        "",
        "Everything on this page was made by "
        + (" then ".join(f"`{c}`" for c in commands) if commands else "`python scripts/reproduce.py --update-repo`")
        + (
            ": it evaluates the committed `models/<task>/`, each trained by `python scripts/train.py --task TASK`"
            " with the task's defaults (the exact command of each, from its record.json, is in the table below: only"
            " call options such as the log root and a time guard are added), with `scripts/evaluate.py`"
            if rep.get("evaluate_models")
            else ": it trains the five tasks side by side on one device, each with `python scripts/train.py --task"
            " TASK` and the task's defaults (the exact command of each is in the table below: only the log root and"
            " the reproduce run's time guard are added), evaluates each policy with `scripts/evaluate.py`"
        ),
        "(randomization off, the first 30 % of each rollout discarded as in the paper, mean and 95 % CI over envs:",
        "Student t over the envs of a run), and writes this page, its figures and `models/<task>/`."
        + (
            (
                f" This run evaluated on {rep.get('device', '?')}, {rep.get('wall_clock_s', 0):.0f} s in all"
                if rep.get("evaluate_models")
                else f" This run: "
                f"{next((r.record['device_name'] for r in runs.values() if r.record), rep.get('device', '?'))}"
                f" ({rep.get('device', '?')}), {rep.get('wall_clock_s', 0):.0f} s in all"
            )
            + f"{' (--quick: toy sizes, not results)' if rep.get('quick') else ''}."
            if rep
            else ""
        ),
        "",
        "## Training",
        "",
        *training_table(runs),
        "",
        "Each `models/<task>/` holds that run's final checkpoint, `config.json`, `record.json` (command, seed, commit,",
        "device, wall-clock, env-steps, library versions), `progress.csv` (per-iteration metrics against",
        "wall-clock) and `exported/` (TorchScript and ONNX). `tests/test_models.py` checks each saved config",
        "equals its task's current defaults.",
        "",
        "![target metrics against wall-clock](figures/results/training_wallclock.png)",
        "",
    ]
    if fwd:
        m = fwd.eval("headline")
        lines += [
            f"## Headline: v_x,cmd = {PAPER_HEADLINE[0]:g} m/s, z_tgt = {PAPER_HEADLINE[1]:g} m (the paper's Fig. 3-5)",
            "",
            f"`{_eval_cmd(fwd, 'headline')}`",
            "",
            *headline_table(m),
            "",
            "![kinematics](figures/results/kinematics.png)",
            "![power](figures/results/power.png)",
            "",
            "More figures of the same rollout: [vertical phase portrait](figures/results/vertical_phase.png),",
            "[efficiency map](figures/results/efficiency_map.png),",
            "[pitch phase portrait](figures/results/pitch_phase.png).",
            "",
            "## The command grid",
            "",
            f"`{_eval_cmd(fwd, 'grid')}` (one batched rollout, {_grid_size(fwd.eval('grid'))}).",
            f"Targets per cell: |v_x - cmd| <= {VX_TOL:g} m/s ({VX_TOL_FAST:g} at {FAST_SPEED:g} m/s), apex error <= "
            f"{APEX_TOL:g} m, no falls.",
            "",
            *grid_table(fwd.eval("grid")),
            "",
            "![grid](figures/results/grid.png)",
            "",
        ]
        step = (fwd.eval("step") or {}).get("step")
        lines += [
            "## A command step inside an episode (the paper's Fig. 3)",
            "",
            f"`{_eval_cmd(fwd, 'step')}`: v_x,cmd {STEP[0]:g} m/s until {STEP[2]:g} s, then {STEP[1]:g} m/s. "
            "Settle time:",
            f"the first time after the step from which the {SETTLE_WINDOW_S:g} s moving average of v_x stays within "
            f"{SETTLE_TOL:g} m/s of {STEP[1]:g}.",
            "",
            f"Settle time: {_ci(step, 'settle_time_s') if step else '-'} s"
            + (f" ({sum(step['settled'])} of {len(step['settled'])} envs settle within the rollout)." if step else "."),
            "",
            "![step](figures/results/step.png)",
            "",
            f"## Tracking across speeds (the paper's Fig. 9), z_tgt = {PAPER_HEADLINE[1]:g} m",
            "",
            f"`{_eval_cmd(fwd, 'sweep')}`",
            "",
            *sweep_table(fwd.eval("sweep")),
            "",
            "![tracking](figures/results/tracking.png)",
            "",
            "## Robustness (same policy, headline command)",
            "",
            *robustness_table(fwd),
            "",
        ]
    lines += [
        "## Ablations (the paper's Sec. IV-D/E), headline command",
        "",
        "Each ablation is trained with its task's defaults: the paper's command box and reward with the ablated term",
        "changed (`tasks/hop_forward.py::ablation_base`), without the recipe's own changes (`env_config` there: the",
        "command curriculum, the kernel width, the waste weight) and for its own budget (the Training table). The",
        "hover baseline is `python scripts/evaluate.py --policy hover` (a PID flight controller, no leg). Reduction",
        "by ours = (P_row - P_ours) / P_row.",
        "",
        *ablation_table({t: r for t, r in runs.items()}, hover),
        "",
        "![power comparison](figures/results/power_comparison.png)",
        "![pitch phase comparison](figures/results/pitch_phase_comparison.png)",
        "",
    ]
    if "hop_in_place" in runs:
        ip = runs["hop_in_place"]
        lines += [
            "## Hopping in place",
            "",
            f"`{_eval_cmd(ip, 'headline')}`",
            "",
            *[
                row
                for row in headline_table(ip.eval("headline"), "- (its 3.32 W is at 1.5 m/s)")
                if "forward velocity" not in row
            ],
            "",
            f"Heights (`{_eval_cmd(ip, 'grid')}`):",
            "",
            *grid_table(ip.eval("grid")),
            "",
        ]
    target_rows = targets(runs)
    lines += ["## Against the targets", "", *target_rows, ""]
    met = sum(row.endswith("| met |") for row in target_rows)
    judged = sum(row.endswith(("| met |", "| **not met** |")) for row in target_rows)
    intro_end = lines.index("## Training")
    lines[intro_end:intro_end] = [f"**Targets met: {met} of {judged}** (table at the end).", ""]
    path = out / "RESULTS.md"
    path.write_text("\n".join(lines))
    return path
