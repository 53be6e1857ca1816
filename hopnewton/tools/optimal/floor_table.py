"""The floor table of ``scripts/optimal_hop.py`` (``hopnewton.FLOOR_TABLE``, docs/optimal_floor.json in a clone, read
by ``scripts/evaluate.py``): its rows and markdown, the merge of re-solved cells into it, its cells read back as
``HopSolution``s, and the speed continuations that reach a cell."""

from __future__ import annotations

import math
import sys
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from hopnewton.tools.optimal.problem import HopSolution


def command_line(argv: list[str] | None = None) -> str:
    return " ".join(["python scripts/optimal_hop.py", *(sys.argv[1:] if argv is None else argv)])


def nearest_periodic(hops: list[dict], vx: float, z: float) -> dict | None:
    """The periodic hop to continue from towards (vx, z): the same height first, then a speed not above vx, then the
    closest speed (and the nearest height, where no hop has this one)."""
    periodic = [h for h in hops if h["feasible"]]
    if not periodic:
        return None
    return min(
        periodic,
        key=lambda h: (
            abs(h["z_m"] - z) > 1e-6,
            abs(h["z_m"] - z),
            h["vx_cmd_m_s"] > vx + 1e-9,
            abs(h["vx_cmd_m_s"] - vx),
            h["mean_power_w"],
        ),
    )


def better(new: dict, old: dict | None) -> bool:
    """A periodic hop beats a non-periodic one; of two periodic hops the lower power wins, of two non-periodic ones
    the lower worst residual (neither is a floor; the nearer to periodic is the better start)."""
    if old is None or new["feasible"] != old["feasible"]:
        return old is None or new["feasible"]
    if new["feasible"]:
        return new["mean_power_w"] < old["mean_power_w"]
    return new["max_scaled_residual"] < old["max_scaled_residual"]


def merge_cells(table: dict | None, records: list[dict]) -> list[dict]:
    """A floor table's ``details`` with ``records`` merged in, cell by cell (``better`` decides), in grid order; cells
    of the old table without a ``command`` get its top-level one (the grid command that wrote it)."""
    cells = {}
    for c in (table or {}).get("details", []):
        c = dict(c)
        c.setdefault("command", table.get("command", "unknown"))
        cells[(round(c["vx_cmd_m_s"], 6), round(c["z_m"], 6))] = c
    for r in records:
        key = (round(r["vx_cmd_m_s"], 6), round(r["z_m"], 6))
        if better(r, cells.get(key)):
            cells[key] = r
    return [cells[k] for k in sorted(cells, key=lambda k: (k[1], k[0]))]


def continuation(v0: float, vx: float, step: float) -> list[float]:
    """The speeds after v0 up to and ending at vx, in equal steps of at most ``step``."""
    n = max(1, math.ceil(abs(vx - v0) / step - 1e-9))
    return [round(v0 + (vx - v0) * k / n, 6) for k in range(1, n + 1)]


def jsonable(value):
    """NumPy scalars and arrays as plain JSON values."""
    if isinstance(value, np.generic | np.ndarray):
        return value.tolist()
    raise TypeError(f"{type(value).__name__} is not JSON serializable")


def ramp_speeds(vx: float, step: float) -> list[float]:
    """0, step, 2 step, ... up to and ending at vx: the continuation that reaches a fast hop from hopping in place."""
    n = max(0, math.ceil(vx / step - 1e-9))
    return [round(vx * k / n, 6) for k in range(n + 1)] if n else [vx]


def floor_markdown(table: dict) -> str:
    """The floor table as markdown: floor, periodicity, the MuJoCo replay's first hop and the command (numbered, listed
    above the table) that made each cell."""
    commands = list(dict.fromkeys(c.get("command", table.get("command", "unknown")) for c in table["details"]))
    lines = [f"{k + 1}. `{cmd}`" for k, cmd in enumerate(commands)] + [
        "",
        "| v_x,cmd [m/s] | z [m] | floor [W] | period [s] | worst tape residual [units] | periodic | "
        "MuJoCo hop 1: worst residual [units], apex [m], fell | command (continuation stages [m/s]) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for c in table["details"]:
        hop = c["replay"][0]
        k = commands.index(c.get("command", table.get("command", "unknown"))) + 1
        stages = f" ({', '.join(f'{v:g}' for v in c['continuation'])})" if c.get("continuation") else ""
        lines.append(
            f"| {c['vx_cmd_m_s']:g} | {c['z_m']:g} | {c['mean_power_w']:.3f} | {c['period_s']:.2f} | "
            f"{c['max_scaled_residual']:.2f} | {'yes' if c['feasible'] else 'no'} | "
            f"{hop['max_scaled_residual']:.2f}, {hop['max_height_m']:.3f}, {'yes' if hop['fell'] else 'no'} | "
            f"{k}{stages} |"
        )
    return "\n".join(lines) + "\n"


def floor_table(cells: list[dict], argv: list[str] | None = None, command: str | None = "") -> dict:
    """The summary that ``evaluate.py`` reads (``hopnewton.FLOOR_TABLE``): one row per command, each with the command
    line that made it; ``command`` (default: this process's) is the table's top-level one, None for a merged table."""
    rows = [
        {
            "vx_cmd_m_s": c["vx_cmd_m_s"],
            "z_m": c["z_m"],
            "floor_w": c["mean_power_w"],
            "replay_w": c["replay"][0]["mean_power_w"],
            "period_s": c["period_s"],
            "feasible": c["feasible"],
            "max_scaled_residual": c["max_scaled_residual"],
            "command": c.get("command", command_line(argv)),
        }
        for c in cells
    ]
    table = {"cells": rows, "details": cells}
    if command is not None:
        table = {"command": command or command_line(argv), **table}
    return table


def solution_from_record(record: dict) -> HopSolution:
    """A hop JSON of ``scripts/optimal_hop.py`` (or a floor table's ``details`` cell) as a ``HopSolution``."""
    from hopnewton.tools.optimal.kernels import RESIDUAL_NAMES
    from hopnewton.tools.optimal.problem import HopSolution

    residual = np.array([record["residual"][k] for k in RESIDUAL_NAMES], np.float64)
    return HopSolution(
        record["vx_cmd_m_s"],
        record["z_m"],
        int(record["n_ctrl"]),
        np.asarray(record["x"], np.float64),
        float(record["mean_power_w"]),
        residual,
        float(record.get("tilt_penalty", 0.0)),
        float("nan"),
        int(record.get("evaluations", 0)),
        float(record.get("runtime_s", 0.0)),
    )


def floor_cell(table: dict, vx_m_s: float, z_m: float) -> HopSolution:
    """The cell (vx_m_s, z_m) of a floor table's ``details`` as a ``HopSolution``."""
    for c in table["details"]:
        if abs(c["vx_cmd_m_s"] - vx_m_s) < 1e-6 and abs(c["z_m"] - z_m) < 1e-6:
            return solution_from_record(c)
    raise ValueError(f"no cell ({vx_m_s:g} m/s, {z_m:g} m) in the floor table")
