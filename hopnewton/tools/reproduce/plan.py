"""What ``scripts/reproduce.py`` runs: the headline command of each task, the sizes of each stage (the recipe's or
``--quick``'s) and each task's evaluations as ``scripts/evaluate.py`` arguments (the headline, the hover baseline,
the command grid, the command step, the speed sweep and the robustness set). The run (:mod:`.run`), the report
(:mod:`.report`) and its tables (:mod:`.tables`) all read it from here."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from hopnewton.eval.settings import DEFAULT_VX, DEFAULT_Z

HEADLINE = {"hop_in_place": (0.0, 0.4)}
"""(v_x,cmd, z_tgt) of each task's headline evaluation; every other task: the paper's 1.5 m/s and 0.4 m."""


PAPER_HEADLINE = (DEFAULT_VX, DEFAULT_Z)


ROBUSTNESS = {
    "mass_0.9": ["--mass-scale", "0.9"],
    "mass_1.1": ["--mass-scale", "1.1"],
    "restitution_0.3": ["--restitution", "0.3"],
}
"""Perturbations of the headline evaluation; the headline itself is the nominal e = 0 (a plastic foot)."""


STEP = (0.5, 1.5, 3.0, 8.0)
"""Command step of the paper's Fig. 3: v_x,cmd 0.5 -> 1.5 m/s at 3 s, an 8 s rollout."""


@dataclass(frozen=True)
class Size:
    """How big each stage runs: the recipe's own sizes, or toy sizes for ``--quick``."""

    train_args: tuple[str, ...]
    """Extra train.py arguments (none for the recipe: the task's defaults are the recipe)."""
    eval_envs: int
    duration_s: float
    trials: int
    step: tuple[float, float, float, float]


FULL = Size(train_args=(), eval_envs=16, duration_s=10.0, trials=16, step=STEP)


QUICK = Size(
    train_args=("--num-envs", "4", "--max-iterations", "1", "--from-scratch"),  # from scratch, as on a GPU
    eval_envs=2,
    duration_s=1.0,
    trials=1,
    step=(0.5, 1.5, 0.4, 1.0),
)


def headline(task: str) -> tuple[float, float]:
    return HEADLINE.get(task, PAPER_HEADLINE)


def evaluations(task: str, size: Size, checkpoint: Path) -> dict[str, list[str]]:
    """{name: evaluate.py arguments} of one trained task (without --out and --device)."""
    vx, z = headline(task)
    common = ["--no-progress", "--num-envs", str(size.eval_envs), "--duration", f"{size.duration_s:g}"]
    runs = {"headline": [*common, "--vx", f"{vx:g}", "--z", f"{z:g}"]}
    if task == "hop_forward":
        runs["hover"] = ["--policy", "hover", *runs["headline"]]
        grid = ["--no-progress", "--grid", "--trials", str(size.trials), "--duration", f"{size.duration_s:g}"]
        v0, v1, t_step, duration = size.step
        runs["grid"] = grid
        runs["step"] = [
            *common[:3],
            "--duration",
            f"{duration:g}",
            "--step",
            f"{v0:g}",
            f"{v1:g}",
            "--step-time",
            f"{t_step:g}",
            "--z",
            f"{z:g}",
        ]
        runs["sweep"] = ["--no-progress", "--sweep", "--trials", str(size.trials), "--z", f"{z:g}"]
        runs["sweep"] += ["--duration", f"{size.duration_s:g}"]
        for name, extra in ROBUSTNESS.items():
            runs[name] = [*runs["headline"], *extra, "--no-figures"]
    elif task == "hop_in_place":
        grid = ["--no-progress", "--grid", "--grid-speeds", "0", "--trials", str(size.trials)]
        runs["grid"] = [*grid, "--duration", f"{size.duration_s:g}"]
    return {
        name: args if "--policy" in args else ["--checkpoint", str(checkpoint), *args] for name, args in runs.items()
    }
