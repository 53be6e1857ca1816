"""``scripts/optimal_hop.py``: the power floor of one command (or of the command grid), its replay check and figure."""

from __future__ import annotations

import json
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hopnewton import REPO_ROOT

GRID_SPEEDS = (0.0, 0.5, 1.0, 1.5, 2.0)
GRID_HEIGHTS = (0.35, 0.5, 0.65)
DEFAULT_OUT = REPO_ROOT / "out" / "optimal"


class OptimalError(ValueError):
    """A user error: printed as one line, exit status 2."""


@dataclass
class OptimalArgs:
    """What one ``scripts/optimal_hop.py`` call does."""

    vx: float = 1.5
    """Commanded mean forward speed [m/s]."""
    z: float = 0.4
    """Apex height of the body COM [m]."""
    check: bool = False
    """Print the gradient check and the unpowered-drop comparison (hopnewton.optimal.checks) and exit."""
    tables: Path | None = None
    """Print the markdown table of a floor table (--grid's floor.json) and exit."""
    replot: Path | None = None
    """Redraw the figure of a hop JSON this script wrote (no optimization; with --policy, beside that policy)."""
    grid: bool = False
    """The command grid GRID_SPEEDS x GRID_HEIGHTS instead of one command (each height from 0 m/s up, through the
    --ramp continuation, each speed warm-starting the next)."""
    periods: tuple[int, ...] = (0, 2)
    """Hop periods tried, in control steps (10 ms) added to the spring-mass estimate; the lowest floor is kept."""
    iters: int = 80
    """L-BFGS-B iterations per penalty stage."""
    replay_hops: int = 3
    """Hops of the open-loop MuJoCo replay."""
    policy: str | None = None
    """A checkpoint (or run folder) whose rollout at the command is drawn beside the optimal hop."""
    out: Path | None = None
    """Output folder (JSON and figures); default a new out/optimal/<time>/."""
    overwrite: bool = False
    """Write into a non-empty --out."""
    floor_json: Path | None = None
    """With --grid: also write the floor table here (docs/optimal_floor.json is the one evaluate.py reads)."""
    ramp: float = 0.25
    """A single command above this speed is reached by a continuation 0, ramp, 2 ramp, ... m/s, each hop
    warm-starting the next (a cold start at 1.5 m/s finds no periodic hop, nor do steps of 0.5 m/s)."""
    device: str = "cpu"


def parse_args(argv: list[str] | None = None) -> OptimalArgs:
    from hopnewton.cli import ArgumentParser

    d = OptimalArgs()
    p = ArgumentParser(prog="optimal_hop.py", description="The power floor of a periodic hop, by differentiating.")
    p.add_argument("--vx", type=float, default=d.vx, help="mean forward speed [m/s] (default 1.5)")
    p.add_argument("--z", type=float, default=d.z, help="apex height [m] (default 0.4)")
    p.add_argument("--grid", action="store_true", help="v_x in {0,0.5,1,1.5,2} x z in {0.35,0.5,0.65}")
    p.add_argument("--check", action="store_true", help="print the gradient and contact checks and exit")
    p.add_argument("--tables", type=Path, metavar="JSON", help="print the markdown table of a floor.json and exit")
    p.add_argument("--replot", type=Path, metavar="JSON", help="redraw the figure of a hop JSON this script wrote")
    p.add_argument("--periods", type=int, nargs="+", default=list(d.periods), help="period offsets [control steps]")
    p.add_argument("--iters", type=int, default=d.iters, help="L-BFGS-B iterations per penalty stage (default 80)")
    p.add_argument("--replay-hops", type=int, default=d.replay_hops, help="hops of the MuJoCo replay (default 3)")
    p.add_argument("--policy", help="checkpoint or run folder to draw beside the optimal hop")
    p.add_argument("--out", type=Path, help="output folder (default: a new out/optimal/<time>/)")
    p.add_argument("--overwrite", action="store_true", help="write into a non-empty --out")
    p.add_argument("--floor-json", type=Path, help="with --grid: also write the floor table here")
    p.add_argument("--ramp", type=float, default=d.ramp, help="speed step of the continuation [m/s] (default 0.25)")
    p.add_argument("--device", default=d.device, help="Warp device (default cpu)")
    a = p.parse_args(argv)
    args = OptimalArgs(
        a.vx, a.z, a.check, a.tables, a.replot, a.grid, tuple(a.periods), a.iters, a.replay_hops, a.policy,
        a.out, a.overwrite, a.floor_json, a.ramp, a.device,
    )  # fmt: skip
    check_args(args)
    return args


def check_args(args: OptimalArgs) -> None:
    if not (math.isfinite(args.vx) and 0.0 <= args.vx <= 3.0):
        raise OptimalError(f"--vx must be in [0, 3] m/s, got {args.vx:g}")
    if not (math.isfinite(args.z) and 0.25 <= args.z <= 1.0):
        raise OptimalError(f"--z must be in [0.25, 1] m (the body stands at 0.13 m), got {args.z:g}")
    if args.iters < 1 or args.replay_hops < 1:
        raise OptimalError("--iters and --replay-hops must be at least 1")
    if not args.periods or any(abs(k) > 20 for k in args.periods):
        raise OptimalError("--periods takes offsets of at most 20 control steps")
    if not (math.isfinite(args.ramp) and args.ramp > 0.0):
        raise OptimalError(f"--ramp must be a positive speed step, got {args.ramp:g}")
    if args.floor_json is not None and not args.grid:
        raise OptimalError("--floor-json needs --grid")
    if args.replot is not None and not args.replot.is_file():
        raise OptimalError(f"--replot {args.replot} not found")
    if args.policy is not None and not Path(args.policy).exists():
        raise OptimalError(f"--policy {args.policy} not found")


def optimize_command(vx: float, z: float, args: OptimalArgs, warm=None, log=print) -> tuple:
    """The lowest-power hop over the period offsets; returns (solution, tape readout)."""
    from hopnewton.optimal.problem import SolveConfig, control_steps, initial_guess, passive_period_s, solve, warm_start
    from hopnewton.optimal.tape import HopTape, TapeConfig

    n0 = control_steps(passive_period_s(z))
    best = None
    for k in args.periods:
        n = n0 + k
        tape = HopTape(n, z, vx, TapeConfig(device=args.device))
        if warm is not None:
            x0 = warm_start(warm.x, warm.n_ctrl, warm.vx_cmd_m_s, n, vx)
        else:
            x0 = initial_guess(n, z, vx)
        log(f"v_x {vx:g} m/s, z {z:g} m, period {n * 0.01:.2f} s ({len(x0)} parameters)")
        sol = solve(tape, x0, SolveConfig(max_iter=args.iters), log=log)
        feasible = np.max(np.abs(sol.scaled_residual())) < 1.0
        if best is None or (feasible, -sol.mean_power_w) > (best[2], -best[0].mean_power_w):
            best = (sol, tape.readout(), feasible)
        del tape
    return best


def run_command(vx: float, z: float, args: OptimalArgs, warm=None, fig_name: str | None = None, log=print) -> dict:
    from hopnewton.optimal.figures import fig_optimal_hop
    from hopnewton.optimal.replay import replay

    t0 = time.perf_counter()
    sol, tape_out, feasible = optimize_command(vx, z, args, warm, log)
    rep = replay(sol, args.replay_hops, args.device)
    first = rep["hops"][0]
    record = sol.to_json()
    record.update(
        feasible=bool(feasible),
        replay=rep["hops"],
        replay_power_error=first["mean_power_w"] / sol.mean_power_w - 1.0,
        runtime_s=time.perf_counter() - t0,
    )
    policy = None
    if args.policy is not None:
        policy = _policy_trace(args, vx, z, sol.period_s)
        record["policy"] = {"path": str(args.policy), "mean_power_w": policy["mean_power_w"]}
    name = fig_name or f"optimal_hop_vx{vx:g}_z{z:g}.png"
    title = (
        f"optimal hop, v_x {vx:g} m/s, apex {z:g} m: {sol.mean_power_w:.2f} W (differentiable), "
        f"{first['mean_power_w']:.2f} W (MuJoCo replay)"
    )
    fig_optimal_hop(tape_out, rep, title, args.out / name, policy)
    record["figure"] = name
    log(
        f"floor v_x {vx:g} m/s, z {z:g} m: {sol.mean_power_w:.3f} W over a {sol.period_s:.2f} s hop "
        f"(worst residual {np.max(np.abs(sol.scaled_residual())):.2f} units{'' if feasible else ', NOT periodic'}); "
        f"MuJoCo replay, hop 1: {first['mean_power_w']:.3f} W ({100 * record['replay_power_error']:+.1f} %), "
        f"worst residual {first['max_scaled_residual']:.2f} units, fell {first['fell']}"
    )
    return record, sol


def replot(args: OptimalArgs) -> tuple[Path, str]:
    """The figure of a hop JSON (one command's, or a cell of a grid's floor.json details) from its solution vector,
    and a line on where the energy goes: stance and flight power, thrust peak (the MuJoCo replay's first hop)."""
    from hopnewton.optimal.figures import fig_optimal_hop
    from hopnewton.optimal.problem import HopSolution, to_params, weights
    from hopnewton.optimal.replay import replay
    from hopnewton.optimal.tape import HopTape, TapeConfig

    try:
        rec = json.loads(args.replot.read_text())
        n, vx, z, x = rec["n_ctrl"], rec["vx_cmd_m_s"], rec["z_m"], np.array(rec["x"], np.float64)
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise OptimalError(f"--replot {args.replot}: not a hop JSON of this script ({exc})") from None
    tape = HopTape(n, z, vx, TapeConfig(device=args.device))
    loss, _ = tape.evaluate(to_params(x, n), weights(1.0))
    out = tape.readout()
    sol = HopSolution(vx, z, n, x, out["energy_j"] / tape.period_s, out["residual"], out["penalty"], loss, 1, 0.0)
    rep = replay(sol, 1, args.device)
    policy = _policy_trace(args, vx, z, sol.period_s) if args.policy is not None else None
    label = f", policy {policy['mean_power_w']:.2f} W" if policy is not None else ""
    title = (
        f"optimal hop, v_x {vx:g} m/s, apex {z:g} m: {sol.mean_power_w:.2f} W (differentiable), "
        f"{rep['hops'][0]['mean_power_w']:.2f} W (MuJoCo replay){label}"
    )
    path = fig_optimal_hop(out, rep, title, args.out / f"optimal_hop_vx{vx:g}_z{z:g}.png", policy)
    return path, energy_split(rep, n * 10, policy)


def energy_split(rep: dict, n_ms: int, policy: dict | None) -> str:
    """Stance and flight shares of the first replayed hop's electrical energy, and when the thrust peaks."""
    p, stance, t = rep["p_elec_w"][:n_ms], rep["contact"][:n_ms] > 0, rep["t_s"][:n_ms]
    e = p.sum() * 1e-3
    k = int(np.argmax(rep["thrust_n"][:n_ms]))
    lift = t[np.flatnonzero(stance)[-1]] if stance.any() else float("nan")
    touch = t[np.flatnonzero(stance)[0]] if stance.any() else float("nan")
    text = (
        f"hop 1 in MuJoCo: stance {touch:.3f}-{lift:.3f} s, {100 * p[stance].sum() * 1e-3 / e:.0f} % of the energy in "
        f"stance (mean {p[stance].mean():.2f} W in stance, {p[~stance].mean():.2f} W in flight); thrust peak "
        f"{rep['thrust_n'][k]:.3f} N at {t[k]:.3f} s"
    )
    return text + (f"; policy {policy['mean_power_w']:.2f} W" if policy is not None else "")


def _policy_trace(args: OptimalArgs, vx: float, z: float, period_s: float) -> dict:
    import tempfile

    from hopnewton.eval_args import parse_args as eval_parse
    from hopnewton.evaluate import evaluate
    from hopnewton.optimal.figures import policy_hops

    with tempfile.TemporaryDirectory(prefix="optimal_policy_") as out:  # the rollout's own outputs are not kept
        eval_args = eval_parse(
            ["--checkpoint", str(args.policy), "--num-envs", "1", "--duration", "6", "--vx", f"{vx:g}"]
            + ["--z", f"{z:g}", "--device", args.device, "--no-figures", "--out", str(Path(out) / "eval")]
        )
        metrics = evaluate(eval_args)
    trace = policy_hops(metrics["_trajectory"], 0, period_s, 1)
    trace["mean_power_w"] = metrics["mean_power_w"]["mean"]
    return trace


def main(argv: list[str] | None = None) -> int:
    from hopnewton.cli import run_cli

    def body() -> None:
        import warp as wp

        args = parse_args(argv)
        wp.config.log_level = wp.LOG_WARNING
        try:
            wp.get_device(args.device)
        except Exception as exc:  # Warp raises a bare RuntimeError for an unknown device
            raise OptimalError(f"--device {args.device}: {exc}") from None
        if args.tables is not None:
            try:
                print(floor_markdown(json.loads(args.tables.read_text())), end="")
            except (OSError, ValueError, KeyError, TypeError) as exc:
                raise OptimalError(f"--tables {args.tables}: not a floor table ({exc})") from None
            return
        if args.check:
            from hopnewton.optimal.checks import print_checks

            print_checks(args.device)
            return
        from hopnewton.outputs import OutputError, check_output_dir, check_output_file, fresh_dir

        try:
            args.out = check_output_dir(args.out, args.overwrite) if args.out else fresh_dir(DEFAULT_OUT)
            if args.floor_json is not None:
                check_output_file(args.floor_json, overwrite=True, flag="--floor-json")
        except OutputError as exc:
            raise OptimalError(str(exc)) from None
        args.out.mkdir(parents=True, exist_ok=True)
        if args.replot is not None:
            path, summary = replot(args)
            print(summary)
            print(f"wrote {path}")
            return
        if not args.grid:
            warm = None
            for vx in ramp_speeds(args.vx, args.ramp)[:-1]:
                _, warm = run_command(vx, args.z, args, warm, fig_name=f"ramp_vx{vx:g}_z{args.z:g}.png")
            record, _ = run_command(args.vx, args.z, args, warm)
            path = args.out / f"optimal_hop_vx{args.vx:g}_z{args.z:g}.json"
            path.write_text(json.dumps(record, indent=1, default=_jsonable))
            print(f"wrote {path} and {args.out / record['figure']}")
            return
        cells = []
        for z in GRID_HEIGHTS:
            warm, previous = None, 0.0
            for vx in GRID_SPEEDS:
                for v in ramp_speeds(vx - previous, args.ramp)[1:-1]:  # the continuation between grid speeds
                    _, warm = run_command(previous + v, z, args, warm, fig_name=f"ramp_vx{previous + v:g}_z{z:g}.png")
                record, warm = run_command(vx, z, args, warm)
                previous = vx
                cells.append(record)
                table = json.dumps(floor_table(cells, argv), indent=1, default=_jsonable)
                (args.out / "floor.json").write_text(table)
                if args.floor_json is not None:
                    args.floor_json.write_text(table)
        print(f"wrote {args.out / 'floor.json'}" + (f" and {args.floor_json}" if args.floor_json else ""))

    return run_cli(body, (OptimalError,))


def _jsonable(value):
    """NumPy scalars and arrays as plain JSON values."""
    if isinstance(value, np.generic | np.ndarray):
        return value.tolist()
    raise TypeError(f"{type(value).__name__} is not JSON serializable")


def ramp_speeds(vx: float, step: float) -> list[float]:
    """0, step, 2 step, ... up to and ending at vx: the continuation that reaches a fast hop from hopping in place."""
    n = max(0, math.ceil(vx / step - 1e-9))
    return [round(vx * k / n, 6) for k in range(n + 1)] if n else [vx]


def floor_markdown(table: dict) -> str:
    """The floor table as markdown: floor, periodicity and the MuJoCo replay's first hop per cell."""
    lines = [
        f"`{table['command']}`",
        "",
        "| v_x,cmd [m/s] | z [m] | floor [W] | period [s] | worst tape residual [units] | periodic | "
        "MuJoCo hop 1: worst residual [units], apex [m], fell |",
        "|---|---|---|---|---|---|---|",
    ]
    for c in table["details"]:
        hop = c["replay"][0]
        lines.append(
            f"| {c['vx_cmd_m_s']:g} | {c['z_m']:g} | {c['mean_power_w']:.3f} | {c['period_s']:.2f} | "
            f"{c['max_scaled_residual']:.2f} | {'yes' if c['feasible'] else 'no'} | "
            f"{hop['max_scaled_residual']:.2f}, {hop['max_height_m']:.3f}, {'yes' if hop['fell'] else 'no'} |"
        )
    return "\n".join(lines) + "\n"


def floor_table(cells: list[dict], argv: list[str] | None = None) -> dict:
    """The summary that ``evaluate.py`` reads (docs/optimal_floor.json): one row per command."""
    rows = [
        {
            "vx_cmd_m_s": c["vx_cmd_m_s"],
            "z_m": c["z_m"],
            "floor_w": c["mean_power_w"],
            "replay_w": c["replay"][0]["mean_power_w"],
            "period_s": c["period_s"],
            "feasible": c["feasible"],
            "max_scaled_residual": c["max_scaled_residual"],
        }
        for c in cells
    ]
    command = " ".join(["python scripts/optimal_hop.py", *(sys.argv[1:] if argv is None else argv)])
    return {"command": command, "cells": rows, "details": cells}
