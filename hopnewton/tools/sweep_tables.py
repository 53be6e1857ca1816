"""The tables of a sweep's ranking.md: one row per training (ranked by grid cells, grid falls, headline power) and,
with several seeds, one line per candidate over its seeds. ``hopnewton.tools.sweep`` writes them."""

from __future__ import annotations

from hopnewton.tools.reproduce.plan import PAPER_HEADLINE


def _fmt(x, d: int = 2) -> str:
    """``x`` with ``d`` decimals, or "-" for a value not measured."""
    return "-" if x is None else f"{x:.{d}f}"


def rank(rows: list[dict]) -> list[dict]:
    """Grid cells meeting all targets (more first), then fewer falls over the grid, then less headline power."""
    return sorted(rows, key=lambda r: (-r["grid_cells_met"], r["grid_falls"], r["headline_power_w"] or 1e9))


def ranking_table(rows: list[dict], title: str) -> str:
    lines = [
        f"# {title}",
        "",
        "Ranked by grid cells meeting all targets, then grid falls, then headline power (scripts/sweep.py). "
        f"Headline: v_x,cmd {PAPER_HEADLINE[0]:g} m/s, z_tgt {PAPER_HEADLINE[1]:g} m, 16 envs; "
        "grid: docs/EVALUATION.md.",
        "",
        "| rank | candidate | iterations | env-steps | train s | grid cells | grid falls | grid power [W] | "
        "headline power [W] | headline v_x [m/s] | headline apex err [m] | headline falls | recipe | command |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for i, r in enumerate(rows, 1):
        recipe = r["task_file"] or ""
        if r["overrides"]:
            recipe += (" + " if recipe else "") + " ".join(r["overrides"])
        steps = f"{r['env_steps'] / 1e6:.1f}M" if r["env_steps"] else "-"
        lines.append(
            f"| {i} | {r['name']} | {r['iterations']} | {steps} | {r['train_wall_s']:.0f} | "
            f"{r['grid_cells_met']} of {r['grid_cells']} | {r['grid_falls']} | "
            f"{_fmt(r['grid_power_w'][0], 1)}-{_fmt(r['grid_power_w'][1], 1)} | {_fmt(r['headline_power_w'])} | "
            f"{_fmt(r['headline_vx'])} | {_fmt(r['headline_apex_error'], 3)} | {r['headline_falls']} | "
            f"{recipe or '-'} | `{r['command']}` |"
        )
    return "\n".join(lines) + "\n"


def summarize_seeds(rows: list[dict]) -> list[dict]:
    """One line per candidate over its seeds' runs: the mean, least and most grid cells met, the grid falls summed,
    the mean headline power and v_x; ranked by mean cells (more first), then mean headline power."""
    groups: dict[str, list[dict]] = {}
    for r in rows:
        groups.setdefault(r.get("candidate", r["name"]), []).append(r)

    def mean(values):
        values = [v for v in values if v is not None]
        return sum(values) / len(values) if values else None

    out = []
    for name, runs in groups.items():
        cells = [r["grid_cells_met"] for r in runs]
        out.append(
            {
                "candidate": name,
                "seeds": sorted(r.get("seed", 0) for r in runs),
                "grid_cells": runs[0]["grid_cells"],
                "grid_cells_met_mean": mean(cells),
                "grid_cells_met_range": [min(cells), max(cells)],
                "grid_falls": sum(r["grid_falls"] for r in runs),
                "headline_power_w_mean": mean([r["headline_power_w"] for r in runs]),
                "headline_vx_mean": mean([r["headline_vx"] for r in runs]),
            }
        )
    return sorted(out, key=lambda g: (-g["grid_cells_met_mean"], g["headline_power_w_mean"] or 1e9))


def seeds_table(groups: list[dict]) -> str:
    lines = [
        "## Over seeds",
        "",
        "Ranked by the mean of grid cells met over the candidate's evaluated seeds, then the mean headline power.",
        "",
        "| rank | candidate | seeds | grid cells (mean, least-most) | grid falls (all seeds) | headline power [W] "
        "(mean) | headline v_x [m/s] (mean) |",
        "|---|---|---|---|---|---|---|",
    ]
    for i, g in enumerate(groups, 1):
        lo, hi = g["grid_cells_met_range"]
        lines.append(
            f"| {i} | {g['candidate']} | {', '.join(map(str, g['seeds']))} | {g['grid_cells_met_mean']:.1f} of "
            f"{g['grid_cells']} ({lo}-{hi}) | {g['grid_falls']} | {_fmt(g['headline_power_w_mean'])} | "
            f"{_fmt(g['headline_vx_mean'])} |"
        )
    return "\n".join(lines) + "\n"
