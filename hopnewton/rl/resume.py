"""One training over several calls: ``--resume RUN/model_K.pt`` continues RUN's training to its budget.

``--max-iterations`` (or the task's budget) counts the whole training, so a run stopped by ``--time-limit-s`` is
finished by resuming its last checkpoint with the same command plus ``--resume``. The continuation must have the
checkpoint run's config (``config.json`` beside it; only where it runs, its folder name and its logger may differ).
Its ``record.json`` then describes the whole training (iterations, env-steps and wall-clock summed over the parts,
each part's command in ``parts``) and its ``progress.csv`` holds the earlier parts' rows followed by this part's,
on one wall-clock and env-step axis.
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass, field
from pathlib import Path

from hopnewton.rl.checkpoints import TrainError

PART_KEYS = ("command", "commit", "device_name", "start_iteration", "iterations", "wall_clock_s")
PART_KEYS += ("stopped_by_time_limit", "finished")
CALL_KEYS = {"env.device", "ppo.run_name", "ppo.logger"}
"""Config keys that may differ between the calls of one training: where it runs, its folder name, its logger."""
NOTE_KEYS = ("killed", "reconstructed")
"""Kept with a part when its record has them: a call ended by its host (a timeout, a machine taken back) before it
wrote its record, which was then written from its log."""


def part_of(record: dict) -> dict:
    """The part-of-a-training summary of one call's record."""
    return {k: record.get(k) for k in PART_KEYS} | {k: record[k] for k in NOTE_KEYS if k in record}


@dataclass
class Continuation:
    """What a resumed run takes over from the run its checkpoint belongs to."""

    checkpoint: Path
    start: int
    """Iterations done before this part (the checkpoint's ``iter`` + 1)."""
    parts: list[dict] = field(default_factory=list)
    """The earlier parts (PART_KEYS), oldest first; empty when the checkpoint's run left no record of them."""
    rows: list[dict] = field(default_factory=list)
    """The earlier parts' progress.csv rows (iterations up to ``start``)."""

    @property
    def known(self) -> bool:
        """The earlier parts are on record and end at this checkpoint."""
        return bool(self.parts) and self.parts[-1]["start_iteration"] + self.parts[-1]["iterations"] == self.start


def continuation(checkpoint: str, start: int, config: dict, env_cfg) -> Continuation:
    """The continuation of ``checkpoint`` (``start`` iterations done) by a run of ``config`` (its config.json
    dict, of the EnvConfig ``env_cfg``); TrainError if the checkpoint's run was trained with another config."""
    from hopnewton.util.config_tree import with_current_names

    path = Path(checkpoint)
    run_dir = path.parent
    cont = Continuation(path, start)
    saved = _read_json(run_dir / "config.json")
    if saved is not None:
        saved["env"] = with_current_names(env_cfg, saved.get("env"))
        for part in ("env", "ppo"):
            diff = _first_difference(saved.get(part), config[part], part, ignore=CALL_KEYS)
            if diff:
                key, old, new = diff
                raise TrainError(
                    f"--resume continues a training with its own config, but {key} is {old!r} in "
                    f"{run_dir / 'config.json'} and {new!r} now (start a new run, or --init-from {path})"
                )
    record = _read_json(run_dir / "record.json")
    if record is not None:
        parts = record.get("parts") or [part_of(record)]
        if parts[-1].get("start_iteration", 0) + parts[-1].get("iterations", 0) == start:
            cont.parts = parts
    if (run_dir / "progress.csv").is_file():
        with (run_dir / "progress.csv").open(newline="") as f:
            cont.rows = [r for r in csv.DictReader(f) if int(r["iteration"]) <= start]
    return cont


def whole_record(part: dict, cont: Continuation | None) -> dict:
    """The record of the whole training whose last part is ``part`` (run_record's dict of this call)."""
    this = part_of(part)
    if cont is None or not cont.known:
        return {**part, "parts": [this]}
    parts = [*cont.parts, this]
    steps_per_iteration = part["env_steps"] // max(part["iterations"], 1)
    total = sum(p["iterations"] for p in parts)
    return {
        **part,
        "command": parts[0]["command"],
        "start_iteration": parts[0]["start_iteration"],
        "iterations": total,
        "env_steps": total * steps_per_iteration,
        "wall_clock_s": round(sum(p["wall_clock_s"] or 0.0 for p in parts), 1),
        "parts": parts,
    }


def _read_json(path: Path) -> dict | None:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def _first_difference(old, new, key: str, ignore: set[str]):
    """(key, old, new) of the first leaf where two JSON trees differ, or None."""
    if key in ignore:
        return None
    if isinstance(old, dict) and isinstance(new, dict):
        for k in sorted(set(old) | set(new)):
            diff = _first_difference(old.get(k), new.get(k), f"{key}.{k}", ignore)
            if diff:
                return diff
        return None
    if key.endswith(".asset") and isinstance(old, str) and isinstance(new, str):
        old, new = Path(old).name, Path(new).name  # an absolute path of another checkout names the same asset
    return None if old == new else (key, old, new)
