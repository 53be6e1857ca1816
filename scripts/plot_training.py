"""Plot training curves: ``python scripts/plot_training.py --out FIG.png LABEL=RUN_DIR [LABEL=RUN_DIR ...]``."""

import sys
from pathlib import Path

from hopnewton.eval.curves import plot_runs
from hopnewton.util.cli import ArgumentParser


def main() -> int:
    p = ArgumentParser(description=__doc__)
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("runs", nargs="+", metavar="LABEL=RUN_DIR")
    args = p.parse_args()
    runs = {}
    for item in args.runs:
        label, _, path = item.rpartition("=")
        run = Path(path)
        if not (run / "config.json").is_file():
            print(f"error: {run} is not a run directory (no config.json)", file=sys.stderr)
            return 2
        runs[label or run.name] = run
    print(f"wrote {plot_runs(runs, args.out)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
