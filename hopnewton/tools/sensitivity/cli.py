"""``scripts/sensitivity.py``: options, output checks, and the run."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import warp as wp
from tyro.conf import arg

from hopnewton.tools.sensitivity.study import (
    DEFAULT_OUT,
    FIGURE_NAMES,
    make_figures,
    markdown_tables,
    run_study,
    study_settings,
)
from hopnewton.util.cli import nargs, parse


class SensitivityError(ValueError):
    """A user error: printed as one line, exit status 2."""


@dataclass
class SensitivityArgs:
    """Impact sensitivity J_xi = d qdot+/d(kd, m_b) of the hopper and parameter identification: what one
    ``scripts/sensitivity.py`` call does."""

    quick: bool = False
    """3 stiffnesses x 2 speeds, one identification seed (< 1 min)."""
    device: str = "cpu"
    """Warp device."""
    stiffness: Annotated[tuple[float, ...] | None, nargs(float)] = None
    """Leg stiffnesses [N/m] (override the preset)."""
    velocity: Annotated[tuple[float, ...] | None, nargs(float)] = None
    """Touchdown speeds [m/s] (override the preset)."""
    seeds: Annotated[tuple[int, ...] | None, nargs(int)] = None
    """Identification noise seeds (override the preset)."""
    json: Path = DEFAULT_OUT / "sensitivity.json"
    """Results JSON (on the command line, default: sensitivity.json in a new out/sensitivity/<time>/);
    the committed one is docs/sensitivity.json (pass it explicitly, with --overwrite)."""
    fig_dir: Path = DEFAULT_OUT / "figures"
    """Folder of the three figures (on the command line, default: figures/ in that same new folder);
    the committed ones are in docs/figures."""
    tables: Annotated[Path | None, arg(metavar="JSON")] = None
    """Print the markdown tables of an existing results JSON and exit (writes nothing)."""
    overwrite: bool = False
    """Replace an existing results JSON and figures; without it they are refused."""


def parse_args(argv: list[str] | None = None) -> SensitivityArgs:
    """The command line as ``SensitivityArgs``; --json and --fig-dir not given: in one new run folder."""
    from hopnewton.util.outputs import fresh_dir

    run_dir = fresh_dir(DEFAULT_OUT)
    return parse(
        SensitivityArgs, argv, default=SensitivityArgs(json=run_dir / "sensitivity.json", fig_dir=run_dir / "figures")
    )


def check_outputs(args: SensitivityArgs) -> None:
    """The JSON and the figures can be written, and are absent unless ``--overwrite``; before the study runs."""
    from hopnewton.util.outputs import OutputError, check_output_dir, check_output_file

    try:
        check_output_file(args.json, args.overwrite, "--json")
        check_output_dir(args.fig_dir, overwrite=True, flag="--fig-dir")  # a shared figure folder may hold others
        for name in FIGURE_NAMES:
            check_output_file(args.fig_dir / name, args.overwrite, "--fig-dir")
    except OutputError as exc:
        raise SensitivityError(str(exc)) from None


def main(argv: list[str] | None = None) -> int:
    from hopnewton.util.cli import run_cli

    def body() -> None:
        args = parse_args(argv)
        wp.config.log_level = wp.LOG_WARNING  # no init banner or per-module load lines
        if args.tables:
            try:
                print(markdown_tables(json.loads(Path(args.tables).read_text())), end="")
            except (OSError, ValueError, KeyError, TypeError) as exc:
                raise SensitivityError(f"cannot read results {args.tables}: {exc}") from None
            return
        try:
            study_settings(args.quick, args.device, args.stiffness, args.velocity, args.seeds)
        except ValueError as exc:
            raise SensitivityError(str(exc)) from None
        check_outputs(args)
        try:
            results = run_study(args.quick, args.device, args.stiffness, args.velocity, args.seeds)
        except ValueError as exc:
            raise SensitivityError(str(exc)) from None
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(results, indent=1) + "\n")
        for path in make_figures(results, args.fig_dir):
            print(f"wrote {path}")
        print(f"wrote {args.json} ({results['runtime_s']:.1f} s)")

    return run_cli(body, (SensitivityError,))
