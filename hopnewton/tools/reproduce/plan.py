"""What ``scripts/reproduce.py`` runs: the headline command of each task, the sizes of each stage (the recipe's or
``--quick``'s) and each task's evaluations (the headline, the hover baseline, the command grid, the command step, the
speed sweep and the robustness set), each as the fields of an :class:`~hopnewton.eval.settings.EvalArgs` that the run
evaluates (:func:`eval_args`) and the report prints as a ``scripts/evaluate.py`` command (:func:`flags`). The run
(:mod:`.run`), the report (:mod:`.report`) and its tables (:mod:`.tables`) all read it from here."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from hopnewton.eval.settings import DEFAULT_STEP_TIME, DEFAULT_VX, DEFAULT_Z, EvalArgs

HEADLINE = {"hop_in_place": (0.0, DEFAULT_Z)}
"""(v_x,cmd, z_tgt) of each task's headline evaluation; every other task: the paper's 1.5 m/s and 0.4 m."""


PAPER_HEADLINE = (DEFAULT_VX, DEFAULT_Z)


ROBUSTNESS = {
    "mass_0.9": {"mass_scale": 0.9},
    "mass_1.1": {"mass_scale": 1.1},
    "restitution_0.3": {"restitution": 0.3},
}
"""Perturbations of the headline evaluation; the headline itself is the nominal e = 0 (a plastic foot)."""


STEP = (0.5, DEFAULT_VX, DEFAULT_STEP_TIME, 8.0)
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
    step=(*STEP[:2], 0.4, 1.0),
)


def headline(task: str) -> tuple[float, float]:
    return HEADLINE.get(task, PAPER_HEADLINE)


def evaluations(task: str, size: Size, checkpoint: Path) -> dict[str, dict]:
    """{name: EvalArgs fields} of one trained task (without ``out`` and ``device``), in the order :func:`flags`
    prints them."""
    vx, z = headline(task)
    common = {"progress": False, "num_envs": size.eval_envs, "duration_s": size.duration_s}
    runs = {"headline": {**common, "vx": vx, "z": z}}
    if task == "hop_forward":
        runs["hover"] = {"policy": "hover", **runs["headline"]}
        runs["grid"] = {"progress": False, "grid": True, "trials": size.trials, "duration_s": size.duration_s}
        v0, v1, t_step, duration = size.step
        runs["step"] = {
            "progress": False,
            "num_envs": size.eval_envs,
            "duration_s": duration,
            "step": (v0, v1),
            "step_time_s": t_step,
            "z": z,
        }
        runs["sweep"] = {"progress": False, "sweep": True, "trials": size.trials, "z": z, "duration_s": size.duration_s}
        for name, extra in ROBUSTNESS.items():
            runs[name] = {**runs["headline"], **extra, "figures": False}
    elif task == "hop_in_place":
        grid = {"progress": False, "grid": True, "grid_speeds": (0.0,), "trials": size.trials}
        runs["grid"] = {**grid, "duration_s": size.duration_s}
    return {
        name: fields if "policy" in fields else {"checkpoint": str(checkpoint), **fields}
        for name, fields in runs.items()
    }


_FLAG_NAMES = {"duration_s": "duration", "step_time_s": "step-time"}
"""The evaluate.py flags not named after their EvalArgs field (``num_envs``: ``--num-envs``)."""


def _text(value) -> str:
    return f"{value:g}" if isinstance(value, float) else str(value)


def flags(fields: dict) -> list[str]:
    """EvalArgs ``fields`` as ``scripts/evaluate.py`` arguments, in their order: ``--grid`` for True, ``--no-figures``
    for False, numbers as ``%g``, a tuple as one flag and its values."""
    out = []
    for key, value in fields.items():
        name = _FLAG_NAMES.get(key, key.replace("_", "-"))
        if isinstance(value, bool):
            out.append(f"--{name}" if value else f"--no-{name}")
        elif isinstance(value, tuple):
            out += [f"--{name}", *(_text(v) for v in value)]
        else:
            out += [f"--{name}", _text(value)]
    return out


def _as_printed(value):
    """A float at the precision :func:`flags` prints it (``%g``), so that the printed command runs what ran."""
    if isinstance(value, tuple):
        return tuple(_as_printed(v) for v in value)
    return float(_text(value)) if isinstance(value, float) else value


def eval_args(fields: dict, device: str, out: Path) -> EvalArgs:
    """The evaluation of ``fields`` (an entry of :func:`evaluations`) on ``device``, written into ``out``."""
    return EvalArgs(**{k: _as_printed(v) for k, v in fields.items()}, device=device, out=out)
