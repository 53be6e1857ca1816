"""Impact sensitivity J_xi = d qdot+/d(kd, m_b) of the hopper (paper eq. (1)) and parameter identification.

    python scripts/sensitivity.py            # full sweep, writes docs/sensitivity.json and docs/figures/
    python scripts/sensitivity.py --quick    # 3 stiffnesses x 2 speeds, one identification seed

See docs/SENSITIVITY.md for the method and the results.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, no usage block
        print(f"sensitivity.py: error: {message}", file=sys.stderr)
        raise SystemExit(2)


def main(argv: list[str] | None = None) -> int:
    parser = _Parser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="small sweep and one identification seed (< 1 min)")
    parser.add_argument("--device", default="cpu", help="Warp device (default cpu)")
    parser.add_argument("--stiffness", type=float, nargs="+", help="leg stiffnesses [N/m] (overrides the preset)")
    parser.add_argument("--velocity", type=float, nargs="+", help="touchdown speeds [m/s] (overrides the preset)")
    parser.add_argument("--seeds", type=int, nargs="+", help="identification noise seeds (overrides the preset)")
    parser.add_argument("--json", default=str(REPO / "docs" / "sensitivity.json"), help="output JSON")
    parser.add_argument(
        "--tables", metavar="JSON", help="print the markdown tables of an existing results JSON and exit"
    )
    parser.add_argument("--fig-dir", default=str(REPO / "docs" / "figures"), help="output folder for the plots")
    args = parser.parse_args(argv)
    if not args.tables:
        for folder in (Path(args.json).parent, Path(args.fig_dir)):
            try:
                folder.mkdir(parents=True, exist_ok=True)
            except OSError as exc:
                parser.error(f"cannot create output folder {folder}: {exc}")

    import os

    os.environ.setdefault("WARP_CACHE_PATH", str(REPO / ".cache" / "warp"))
    import warp as wp

    wp.config.log_level = wp.LOG_WARNING  # no init banner or per-module load lines
    from hopnewton.sensitivity import make_figures, markdown_tables, run_study

    if args.tables:
        try:
            print(markdown_tables(json.loads(Path(args.tables).read_text())), end="")
        except (OSError, ValueError, KeyError) as exc:
            print(f"sensitivity.py: error: cannot read results {args.tables}: {exc}", file=sys.stderr)
            return 2
        return 0

    try:
        results = run_study(
            quick=args.quick, device=args.device, leg_k_n_m=args.stiffness, v_td_m_s=args.velocity, seeds=args.seeds
        )
    except ValueError as exc:
        print(f"sensitivity.py: error: {exc}", file=sys.stderr)
        return 2
    try:
        Path(args.json).write_text(json.dumps(results, indent=1) + "\n")
        paths = make_figures(results, args.fig_dir)
    except OSError as exc:
        print(f"sensitivity.py: error: cannot write results: {exc}", file=sys.stderr)
        return 2
    for p in paths:
        print(f"wrote {p}")
    print(f"wrote {args.json} ({results['runtime_s']:.1f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
