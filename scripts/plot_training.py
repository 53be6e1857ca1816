"""Plot training curves: ``python scripts/plot_training.py --out FIG.png LABEL=RUN_DIR [LABEL=RUN_DIR ...]``."""

import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

from tyro.conf import Positional

from hopnewton.eval.curves import plot_runs
from hopnewton.util.cli import nargs, parse


@dataclass
class PlotTrainingArgs:
    """Plot training curves of runs side by side."""

    out: Path
    """The figure."""
    runs: Annotated[Positional[tuple[str, ...]], nargs(str, metavar="LABEL=RUN_DIR")]
    """The runs, each a run directory (holding config.json) with its label in the legend."""


def main() -> int:
    args = parse(PlotTrainingArgs)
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
