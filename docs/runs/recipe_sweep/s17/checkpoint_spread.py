"""The grid cells of several checkpoints of a training: each is evaluated as the sweep evaluates a candidate (grid 8
envs per cell x 10 s, headline 16 envs x 10 s, scripts/evaluate.py) unless DIR already has it, and one table of them
with the spread is printed and written to DIR/spread.md and DIR/spread.json (s17's README: how much a run's cells move
between checkpoints 100 iterations apart).

    python docs/runs/recipe_sweep/s17/checkpoint_spread.py CKPT_OR_RUN_FOLDER [...] --out DIR [--last K] [--seed S]

A run folder stands for its last K checkpoints (model_*.pt, by iteration).
"""

import argparse
import json
import re
import statistics
import subprocess
import sys
from pathlib import Path

from hopnewton.rl.checkpoints import iteration
from hopnewton.tools.sweep import SweepArgs, eval_commands, evaluation_summary


def checkpoints(paths: list[Path], last: int) -> list[Path]:
    out = []
    for path in paths:
        if path.is_dir():
            found = sorted(path.glob("model_*.pt"), key=iteration)
            if not found:
                raise SystemExit(f"error: {path} has no model_*.pt")
            out += found[-last:]
        elif path.is_file() and re.fullmatch(r"model_\d+\.pt", path.name):
            out.append(path)
        else:
            raise SystemExit(f"error: {path} is neither a model_*.pt checkpoint nor a run folder with them")
    return out


def label(ckpt: Path) -> str:
    return f"{ckpt.parent.name}_{iteration(ckpt)}"


def evaluate(ckpt: Path, out: Path, seed: int) -> None:
    """The sweep's two evaluations of ``ckpt`` into ``out`` (its defaults: scripts/sweep.py's eval_commands), with
    this evaluation seed and no grid figures; one already there is kept."""
    for kind, cmd in eval_commands(ckpt, out, SweepArgs(spec=Path(), out=out)).items():
        if not (out / f"eval_{kind}" / "metrics.json").is_file():
            extra = ["--seed", str(seed)] + ([] if "--no-figures" in cmd else ["--no-figures"])
            subprocess.run([*cmd, *extra], check=True, stdout=subprocess.DEVNULL)


def table(rows: list[dict]) -> str:
    lines = ["| checkpoint | iteration | grid cells | grid falls | headline power [W] | headline v_x [m/s] |"]
    lines.append("|---|---:|---:|---:|---:|---:|")
    for r in rows:
        lines.append(
            f"| {Path(r['checkpoint']).parent.name} | {r['iteration']} | {r['grid_cells_met']} of 15 | "
            f"{r['grid_falls']} | {r['headline_power_w']:.2f} | {r['headline_vx']:.2f} |"
        )
    cells = [r["grid_cells_met"] for r in rows]
    lines.append("")
    lines.append(
        f"{len(rows)} checkpoints: grid cells mean {statistics.mean(cells):.1f}, least {min(cells)}, most {max(cells)}"
        f"; headline power mean {statistics.mean(r['headline_power_w'] for r in rows):.2f} W"
    )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("paths", type=Path, nargs="+", help="model_*.pt checkpoints or run folders")
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--last", type=int, default=5, help="checkpoints per run folder (default 5)")
    p.add_argument("--seed", type=int, default=0, help="evaluation seed (default 0, the sweep's)")
    p.add_argument("--no-eval", action="store_true", help="tabulate what DIR has; evaluate nothing")
    args = p.parse_args(argv)
    if args.last < 1:
        p.error(f"--last must be at least 1, got {args.last}")
    rows = []
    for ckpt in checkpoints(args.paths, args.last):
        out = args.out / label(ckpt)
        if not args.no_eval:
            evaluate(ckpt, out, args.seed)
        summary = evaluation_summary(out)
        if summary is None:
            p.error(f"{out}: not evaluated (run without --no-eval)")
        rows.append({"checkpoint": str(ckpt), "iteration": iteration(ckpt), **summary})
    text = table(rows)
    print(text)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "spread.md").write_text(text + "\n")
    (args.out / "spread.json").write_text(json.dumps(rows, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
