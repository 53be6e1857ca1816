"""Two trainings' progress.csv side by side: the first iteration whose row differs (wall-clock aside) and the first
iteration at which each one's command bound rose above its start (s16's README, the bit-exact gate).

    python docs/runs/recipe_sweep/s16/same_until_gate.py A/progress.csv B/progress.csv
"""

import argparse
import csv
import sys
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("a", type=Path)
    p.add_argument("b", type=Path)
    args = p.parse_args(argv)
    runs = []
    for path in (args.a, args.b):
        if not path.is_file():
            p.error(f"{path}: no such file")
        rows = list(csv.DictReader(path.open()))
        if not rows or not {"iteration", "vx_cmd_max"} <= set(rows[0]):
            p.error(f"{path}: not a training's progress.csv (no rows with iteration and vx_cmd_max)")
        runs.append(rows)
    a, b = runs
    keys = [k for k in a[0] if k != "wall_s"]
    differ = next((x["iteration"] for x, y in zip(a, b, strict=False) if any(x[k] != y[k] for k in keys)), None)
    print(f"{len(a)} and {len(b)} rows; first differing iteration: {differ or 'none'}")
    for name, rows in (("A", a), ("B", b)):
        start = float(rows[0]["vx_cmd_max"])
        rose = next((r["iteration"] for r in rows if float(r["vx_cmd_max"]) > start), None)
        print(f"{name}: the bound first above {start:g} m/s at iteration {rose or 'never'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
