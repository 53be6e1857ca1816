"""``scripts/optimal_hop.py``: the power floor of one command (or of the command grid), its replay check and figure."""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import numpy as np
from tyro.conf import Suppress, arg

from hopnewton import REPO_ROOT
from hopnewton.eval.settings import DEFAULT_VX, DEFAULT_Z, GRID_HEIGHTS, GRID_SPEEDS
from hopnewton.tools.optimal.floor_table import (
    command_line,
    continuation,
    floor_markdown,
    floor_table,
    jsonable,
    merge_cells,
    nearest_periodic,
    ramp_speeds,
)
from hopnewton.util.cli import nargs

DEFAULT_OUT = REPO_ROOT / "out" / "optimal"


class OptimalError(ValueError):
    """A user error: printed as one line, exit status 2."""


@dataclass
class OptimalArgs:
    """What one ``scripts/optimal_hop.py`` call does."""

    vx: float = DEFAULT_VX
    """Commanded mean forward speed [m/s]."""
    z: float = DEFAULT_Z
    """Apex height of the body COM [m]."""
    check: bool = False
    """Print the gradient check and the unpowered-drop comparison (hopnewton.tools.optimal.checks) and exit."""
    tables: Annotated[Path | None, arg(metavar="JSON")] = None
    """Print the markdown table of a floor table (--grid's floor.json) and exit; with --out, also draw
    <out>/floor_grid.png (the floor against the speed, per height)."""
    replot: Annotated[Path | None, arg(metavar="JSON")] = None
    """Redraw the figure of a hop JSON this script wrote (no optimization; with --policy, beside that policy). The
    hop held in MuJoCo under feedback, the study of docs/OPTIMAL.md's closed loop, is ``python -m studies.optimal.hold``
    on such a JSON (studies/README.md)."""
    grid: bool = False
    """The command grid GRID_SPEEDS x GRID_HEIGHTS instead of one command (each height from 0 m/s up, through the
    --ramp continuation, each speed warm-starting the next)."""
    periods: Annotated[tuple[int, ...], nargs(int)] = (0, 2)
    """Hop periods tried, in control steps (10 ms) added to the spring-mass estimate; the lowest floor is kept."""
    iters: int = 80
    """L-BFGS-B iterations per penalty stage."""
    stall_rounds: int = 0
    """Rounds of Adam steps and a fresh L-BFGS-B where L-BFGS-B stalls (stops within 2 iterations, claiming
    convergence) short of a periodic hop (SolveConfig.stall_rounds; 0, the first grid's: only where it fails)."""
    restore_steps: int = 12
    """Levenberg-Marquardt steps on the residuals alone where the last penalty stage ends short of a periodic hop
    (SolveConfig.restore_steps; 0: none, the behaviour of the grids before it)."""
    replay_hops: int = 3
    """Hops of the open-loop MuJoCo replay."""
    policy: str | None = None
    """A checkpoint (or run folder) whose rollout at the command is drawn beside the optimal hop."""
    out: Path | None = None
    """Output folder (JSON and figures); default a new out/optimal/<time>/."""
    overwrite: bool = False
    """Write into a non-empty --out."""
    floor_json: Path | None = None
    """With --grid: also write the floor table here (docs/optimal_floor.json, ``hopnewton.FLOOR_TABLE``, is the one
    evaluation reads; the wheel carries it)."""
    cells: Annotated[tuple[tuple[float, float], ...], nargs(cell_arg, metavar="V:Z")] = ()
    """Solve only these (v_x, z) commands (``--cells V:Z ...``), each by a continuation from the nearest periodic hop
    of the --warm files and the --floor-json table (same height, highest speed not above the command; a cold start
    from 0 m/s where there is none), merged into --floor-json (a cell is replaced only by a better hop: periodic
    before not, then the lower power)."""
    warm: Annotated[tuple[Path, ...], nargs(Path, metavar="JSON")] = ()
    """With --cells: hop JSONs this script wrote (one command's, or a floor table's ``details``) to warm-start from."""
    refine: int = 1
    """With --cells: how often per cell a non-periodic continuation stage is retried via the speed halfway between
    it and the last periodic hop."""
    ramp: float = 0.25
    """A single command above this speed is reached by a continuation 0, ramp, 2 ramp, ... m/s, each hop
    warm-starting the next (a cold start at 1.5 m/s finds no periodic hop, nor do steps of 0.5 m/s)."""
    device: str = "cpu"
    """Warp device."""
    argv: Suppress[tuple[str, ...] | None] = None
    """The command line (None: sys.argv), recorded with each hop as the command that made it."""


def parse_args(argv: list[str] | None = None) -> OptimalArgs:
    """The command line as ``OptimalArgs`` (its fields are the flags, their docstrings the help), checked."""
    from hopnewton.util.cli import parse

    description = "The power floor of a periodic hop, by differentiating."
    args = parse(OptimalArgs, argv, prog="optimal_hop.py", description=description)
    args.argv = None if argv is None else tuple(argv)
    check_args(args)
    return args


def check_args(args: OptimalArgs) -> None:
    if not (math.isfinite(args.vx) and 0.0 <= args.vx <= 3.0):
        raise OptimalError(f"--vx must be in [0, 3] m/s, got {args.vx:g}")
    if not (math.isfinite(args.z) and 0.25 <= args.z <= 1.0):
        raise OptimalError(f"--z must be in [0.25, 1] m (the body stands at 0.13 m), got {args.z:g}")
    if args.iters < 1 or args.replay_hops < 1:
        raise OptimalError("--iters and --replay-hops must be at least 1")
    if not 0 <= args.stall_rounds <= 10:
        raise OptimalError(f"--stall-rounds must be in [0, 10], got {args.stall_rounds}")
    if not 0 <= args.restore_steps <= 100:
        raise OptimalError(f"--restore-steps must be in [0, 100], got {args.restore_steps}")
    if not args.periods or any(abs(k) > 20 for k in args.periods):
        raise OptimalError("--periods takes offsets of at most 20 control steps")
    if not (math.isfinite(args.ramp) and args.ramp > 0.0):
        raise OptimalError(f"--ramp must be a positive speed step, got {args.ramp:g}")
    if args.floor_json is not None and not (args.grid or args.cells):
        raise OptimalError("--floor-json needs --grid or --cells")
    if args.grid and args.cells:
        raise OptimalError("--grid and --cells exclude each other")
    if (args.warm or args.refine != OptimalArgs.refine) and not args.cells:
        raise OptimalError("--warm and --refine need --cells")
    if args.refine < 0:
        raise OptimalError(f"--refine must be at least 0, got {args.refine}")
    for vx, z in args.cells:
        if not (math.isfinite(vx) and 0.0 <= vx <= 3.0 and math.isfinite(z) and 0.25 <= z <= 1.0):
            raise OptimalError(f"--cells {vx:g}:{z:g}: v_x must be in [0, 3] m/s and z in [0.25, 1] m")
    for path in args.warm:
        if not path.is_file():
            raise OptimalError(f"--warm {path} not found")
    if args.replot is not None and not args.replot.is_file():
        raise OptimalError(f"--replot {args.replot} not found")
    if args.policy is not None and not Path(args.policy).exists():
        raise OptimalError(f"--policy {args.policy} not found")


def cell_arg(text: str) -> tuple[float, float]:
    """``V:Z`` -> (v_x, z); a ValueError in argparse's words otherwise (``--cells`` turns it into a usage error)."""
    try:
        vx, z = (float(v) for v in text.split(":"))
    except ValueError:
        raise ValueError(f"invalid V:Z cell value: {text!r}") from None
    return vx, z


def optimize_command(vx: float, z: float, args: OptimalArgs, warm=None, log=print) -> tuple:
    """The lowest-power hop over the period offsets; returns (solution, tape readout)."""
    from hopnewton.tools.optimal import problem
    from hopnewton.tools.optimal.tape import HopTape, TapeConfig

    n0 = problem.control_steps(problem.passive_period_s(z))
    best = None
    for k in args.periods:
        n = n0 + k
        tape = HopTape(n, z, vx, TapeConfig(device=args.device))
        if warm is not None:
            x0 = problem.warm_start(warm.x, warm.n_ctrl, warm.vx_cmd_m_s, n, vx)
        else:
            x0 = problem.initial_guess(n, z, vx)
        log(f"v_x {vx:g} m/s, z {z:g} m, period {n * 0.01:.2f} s ({len(x0)} parameters)")
        cfg = problem.SolveConfig(max_iter=args.iters, stall_rounds=args.stall_rounds, restore_steps=args.restore_steps)
        sol = problem.solve(tape, x0, cfg, log=log)
        feasible = np.max(np.abs(sol.scaled_residual())) < 1.0
        if best is None or (feasible, -sol.mean_power_w) > (best[2], -best[0].mean_power_w):
            best = (sol, tape.readout(), feasible)
        del tape
    return best


def run_command(vx: float, z: float, args: OptimalArgs, warm=None, fig_name: str | None = None, log=print) -> dict:
    from hopnewton.tools.optimal.figures import fig_optimal_hop
    from hopnewton.tools.optimal.replay import replay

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
        command=command_line(args.argv),
    )
    policy = None
    if args.policy is not None:
        policy = policy_trace(args, vx, z, sol.period_s)
        record["policy"] = {"path": str(args.policy), "mean_power_w": policy["mean_power_w"]}
    name = fig_name or f"optimal_hop_vx{vx:g}_z{z:g}.png"
    fig_optimal_hop(tape_out, rep, hop_title(sol, first["mean_power_w"]), args.out / name, policy)
    record["figure"] = name
    log(
        f"floor v_x {vx:g} m/s, z {z:g} m: {sol.mean_power_w:.3f} W over a {sol.period_s:.2f} s hop "
        f"(worst residual {np.max(np.abs(sol.scaled_residual())):.2f} units{'' if feasible else ', NOT periodic'}); "
        f"MuJoCo replay, hop 1: {first['mean_power_w']:.3f} W ({100 * record['replay_power_error']:+.1f} %), "
        f"worst residual {first['max_scaled_residual']:.2f} units, fell {first['fell']}"
    )
    return record, sol


def hop_title(sol, replay_w: float, label: str = "") -> str:
    """The figure's title: the command, the floor and the MuJoCo replay's first hop's power [W]."""
    return (
        f"optimal hop, v_x {sol.vx_cmd_m_s:g} m/s, apex {sol.z_m:g} m: {sol.mean_power_w:.2f} W (differentiable), "
        f"{replay_w:.2f} W (MuJoCo replay){label}"
    )


def load_hop(path: Path, device: str = "cpu", flag: str = "--replot") -> tuple:
    """A hop JSON this script wrote (one command's, or a cell of a floor table's ``details`` written out as it is) on
    the tape: its ``HopSolution`` (power, residual and penalty as the tape says) and the tape's readout."""
    from hopnewton.tools.optimal.problem import HopSolution, to_params, weights
    from hopnewton.tools.optimal.tape import HopTape, TapeConfig

    try:
        rec = json.loads(path.read_text())
        n, vx, z, x = rec["n_ctrl"], rec["vx_cmd_m_s"], rec["z_m"], np.array(rec["x"], np.float64)
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise OptimalError(f"{flag} {path}: not a hop JSON of this script ({exc})") from None
    tape = HopTape(n, z, vx, TapeConfig(device=device))
    loss, _ = tape.evaluate(to_params(x, n), weights(1.0))
    out = tape.readout()
    sol = HopSolution(vx, z, n, x, out["energy_j"] / tape.period_s, out["residual"], out["penalty"], loss, 1, 0.0)
    return sol, out


def replot(args: OptimalArgs) -> tuple[Path, str]:
    """The figure of a hop JSON (one command's, or a cell of a grid's floor.json details) from its solution vector,
    and a line on where the energy goes: stance and flight power, thrust peak (the MuJoCo replay's first hop)."""
    from hopnewton.tools.optimal.figures import fig_optimal_hop
    from hopnewton.tools.optimal.replay import replay

    sol, out = load_hop(args.replot, args.device)
    vx, z = sol.vx_cmd_m_s, sol.z_m
    rep = replay(sol, 1, args.device)
    policy = policy_trace(args, vx, z, sol.period_s) if args.policy is not None else None
    label = f", policy {policy['mean_power_w']:.2f} W" if policy is not None else ""
    title = hop_title(sol, rep["hops"][0]["mean_power_w"], label)
    path = fig_optimal_hop(out, rep, title, args.out / f"optimal_hop_vx{vx:g}_z{z:g}.png", policy)
    return path, energy_split(rep, sol.n_ctrl * 10, policy)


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


def policy_trace(args: OptimalArgs, vx: float, z: float, period_s: float) -> dict:
    """``args.policy``'s rollout at the command (one env, 6 s, on ``args.device``) as ``figures.policy_hops``' traces of
    its last hop, with its mean power [W]."""
    import tempfile

    from hopnewton.eval.evaluate import evaluate
    from hopnewton.eval.settings import EvalArgs
    from hopnewton.tools.optimal.figures import policy_hops

    with tempfile.TemporaryDirectory(prefix="optimal_policy_") as out:  # the rollout's own outputs are not kept
        eval_args = EvalArgs(checkpoint=str(args.policy), num_envs=1, duration_s=6.0, vx=float(f"{vx:g}"),
                             z=float(f"{z:g}"), device=args.device, figures=False, out=Path(out) / "eval")  # fmt: skip
        metrics = evaluate(eval_args)
    trace = policy_hops(metrics["_trajectory"], 0, period_s, 1)
    trace["mean_power_w"] = metrics["mean_power_w"]["mean"]
    return trace


def main(argv: list[str] | None = None) -> int:
    from hopnewton.util.cli import run_cli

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
                table = json.loads(args.tables.read_text())
                print(floor_markdown(table), end="")
            except (OSError, ValueError, KeyError, TypeError) as exc:
                raise OptimalError(f"--tables {args.tables}: not a floor table ({exc})") from None
            if args.out is not None:  # and its figure
                from hopnewton.tools.optimal.figures import fig_floor_grid

                print(f"wrote {fig_floor_grid(table, args.out / 'floor_grid.png')}")
            return
        if args.check:
            from hopnewton.tools.optimal.checks import print_checks

            print_checks(args.device)
            return
        from hopnewton.util.outputs import OutputError, check_output_dir, check_output_file, fresh_dir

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
        if args.cells:
            solve_cells(args, log=print)
            return
        if not args.grid:
            warm = None
            for vx in ramp_speeds(args.vx, args.ramp)[:-1]:
                _, warm = run_command(vx, args.z, args, warm, fig_name=f"ramp_vx{vx:g}_z{args.z:g}.png")
            record, _ = run_command(args.vx, args.z, args, warm)
            path = args.out / f"optimal_hop_vx{args.vx:g}_z{args.z:g}.json"
            path.write_text(json.dumps(record, indent=1, default=jsonable))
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
                table = json.dumps(floor_table(cells, argv), indent=1, default=jsonable)
                (args.out / "floor.json").write_text(table)
                if args.floor_json is not None:
                    args.floor_json.write_text(table)
        print(f"wrote {args.out / 'floor.json'}" + (f" and {args.floor_json}" if args.floor_json else ""))

    return run_cli(body, (OptimalError,))


def load_hops(paths) -> list[dict]:
    """The hop records of JSONs this script wrote: one command's hop, or every cell of a floor table's ``details``."""
    hops = []
    for path in paths:
        try:
            data = json.loads(Path(path).read_text())
            records = data["details"] if "details" in data else [data]
            for r in records:
                missing = [k for k in ("n_ctrl", "vx_cmd_m_s", "z_m", "x", "feasible", "mean_power_w") if k not in r]
                if missing:
                    raise KeyError(", ".join(missing))
                r["x"] = np.asarray(r["x"], np.float64)
                r.setdefault("source", str(path))
            hops.extend(records)
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise OptimalError(f"{path}: not a hop JSON or floor table of this script ({exc})") from None
    return hops


def solve_cells(args: OptimalArgs, log=print) -> list[dict]:
    """``--cells``: each command by a continuation from the nearest periodic hop; every stage's hop JSON in --out,
    each target's result merged into --floor-json as soon as it is solved."""
    from types import SimpleNamespace

    table = None
    pool = load_hops(args.warm)
    if args.floor_json is not None and args.floor_json.is_file():
        table = json.loads(args.floor_json.read_text())
        pool += load_hops([args.floor_json])
    results = []
    for vx, z in args.cells:
        start = nearest_periodic(pool, vx, z)
        if start is None or abs(start["z_m"] - z) > 1e-6:
            warm, v_last = None, 0.0  # no periodic hop at this height: from hopping in place
            pending = ramp_speeds(vx, args.ramp)
            origin = "a cold start at 0 m/s"
        else:
            warm = SimpleNamespace(**{**start, "x": np.asarray(start["x"], np.float64)})
            v_last = start["vx_cmd_m_s"]
            pending = continuation(v_last, vx, args.ramp)
            origin = f"the periodic hop at {v_last:g} m/s of {start.get('source', 'this run')}"
        log(f"cell ({vx:g} m/s, {z:g} m): from {origin}, stages {pending}")
        stages, refines, record, tried = [], args.refine, None, {}
        while pending:
            v = pending.pop(0)
            if (v, v_last) in tried:  # the same stage from the same hop: the solve is deterministic
                log(f"  {v:g} m/s from {v_last:g} m/s was solved above: not again")
                record = tried[v, v_last]
                continue
            record, sol = run_command(v, z, args, warm, fig_name=f"hop_vx{v:g}_z{z:g}.png", log=log)
            record["warm_from"] = origin if not stages else f"this run's {v_last:g} m/s stage"
            path = args.out / f"hop_vx{v:g}_z{z:g}.json"
            path.write_text(json.dumps(record, indent=1, default=jsonable))
            pool.append({**record, "source": str(path)})
            stages.append(v)
            tried[v, v_last] = record
            if record["feasible"]:
                warm, v_last = sol, v
            elif refines > 0 and abs(v - v_last) > 0.05:
                refines -= 1
                pending[:0] = [round(0.5 * (v + v_last), 6), v]  # a smaller step from the last periodic hop
                log(f"  not periodic at {v:g} m/s: retrying via {pending[0]:g} m/s from {v_last:g} m/s")
            # else: the next stage starts again from the last periodic hop
        record["continuation"] = stages
        results.append(record)
        if args.floor_json is not None:
            cells = merge_cells(table, results)
            table = floor_table(cells, args.argv, command=None)
            args.floor_json.write_text(json.dumps(table, indent=1, default=jsonable))
            kept = next(c for c in cells if abs(c["vx_cmd_m_s"] - vx) < 1e-6 and abs(c["z_m"] - z) < 1e-6)
            verdict = "updated" if kept is record else "kept (the old hop is better)"
            log(f"{args.floor_json}: cell ({vx:g}, {z:g}) {verdict}")
    return results
