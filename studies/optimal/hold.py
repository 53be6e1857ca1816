"""``python -m studies.optimal.hold HOP``: an optimized hop (a hop JSON of ``scripts/optimal_hop.py``) held in MuJoCo
under feedback, apex to apex: the stride controller (``closed_loop``) or, with ``--fixed-point``, MuJoCo's own fixed
point near it under the LQR (``fixed_point``) or with ``--plan`` each hop planned in MuJoCo (``shooting``). Writes the
record ``closed_loop_vx<V>_z<Z>.json`` and the figure of the hop with the closed loop's first hop over it
(docs/OPTIMAL.md, "The closed loop"; studies/README.md)."""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

from tyro.conf import Positional, Suppress, arg

from hopnewton.tools.optimal.optimal_hop import (
    DEFAULT_OUT,
    OptimalError,
    energy_split,
    hop_title,
    load_hop,
    policy_trace,
)
from hopnewton.util.cli import nargs
from studies.optimal.shooting import FixedPointRun


@dataclass
class HoldArgs:
    """What one ``python -m studies.optimal.hold`` call does."""

    hop: Annotated[Positional[Path], arg(metavar="HOP")]
    """A hop JSON of ``scripts/optimal_hop.py`` (one command's, or a floor table's cell written out as it is)."""
    hops: int = 20
    """Hops in MuJoCo from the optimized (or the fixed point's) apex."""
    fixed_point: bool = False
    """Around MuJoCo's own fixed point near the optimized hop instead of the stride controller (``fixed_point``: the
    fixed point of the one-hop map with the touchdown phase, the phase rule, the LQR on the map there, FP_GAINS' inner
    loops). The five below, ``shooting.FixedPointRun``'s fields (their defaults this path's): the headline hop held
    for 20 hops (``HEADLINE_RUN``) takes ``--fp-descent 1 --fp-phase 0.87 --apex-time --roll-gains 0.15 0.02 0.3
    --plan``."""
    plan: bool = False
    """With --fixed-point: each hop's inputs solved in MuJoCo itself (``shooting.shooting_closed_loop``)."""
    fp_descent: float = 0.0
    """With --fixed-point: the descent input's start in the fixed-point solve [FP_STEPS units]."""
    fp_phase: float | None = None
    """With --fixed-point: the foot's arrival phase at the fixed point (None: ``FixedPointConfig.phase``)."""
    apex_time: bool = False
    """With --fixed-point: ``StrideGains(apex_time=True)`` (the feed-forward before the touchdown from the apex)."""
    roll_gains: Annotated[tuple[float, ...] | None, nargs(float, 3, "ROLL RATE LEAN")] = None
    """With --fixed-point: the hops' roll loop (roll, roll_rate, roll_lean of ``StrideGains``; None: FP_GAINS')."""
    policy: str | None = None
    """A checkpoint (or run folder) whose rollout at the hop's command is drawn beside it."""
    out: Path | None = None
    """Output folder (the record and the figure); default a new out/optimal/<time>/."""
    overwrite: bool = False
    """Write into a non-empty --out."""
    device: str = "cpu"
    """Warp device."""
    argv: Suppress[tuple[str, ...] | None] = None
    """The command line (None: sys.argv), recorded as the command that made the record."""


def parse_args(argv: list[str] | None = None) -> HoldArgs:
    """The command line as ``HoldArgs`` (its fields are the flags, their docstrings the help), checked."""
    from hopnewton.util.cli import parse

    description = "An optimized hop held in MuJoCo under feedback, apex to apex."
    args = parse(HoldArgs, argv, prog="python -m studies.optimal.hold", description=description)
    args.argv = None if argv is None else tuple(argv)
    check_args(args)
    return args


def check_args(args: HoldArgs) -> None:
    if not 1 <= args.hops <= 100:
        raise OptimalError(f"--hops must be in [1, 100], got {args.hops}")
    run = fixed_point_run(args)
    if run != FixedPointRun() and not args.fixed_point:
        raise OptimalError("--plan, --fp-descent, --fp-phase, --apex-time and --roll-gains need --fixed-point")
    if not args.hop.is_file():
        raise OptimalError(f"{args.hop} not found")
    if args.policy is not None and not Path(args.policy).exists():
        raise OptimalError(f"--policy {args.policy} not found")


def fixed_point_run(args: HoldArgs) -> FixedPointRun:
    """The --fixed-point options as a ``shooting.FixedPointRun``."""
    roll = None if args.roll_gains is None else tuple(args.roll_gains)
    try:
        return FixedPointRun(args.fp_descent, args.fp_phase, args.apex_time, roll, args.plan)
    except ValueError as exc:
        raise OptimalError(f"--fixed-point: {exc}") from None


def closed_loop_check(sol, args: HoldArgs, log=print) -> dict:
    """``args.hops`` hops of the optimized hop in MuJoCo under the stride controller, or with ``args.fixed_point``
    around MuJoCo's own fixed point (``shooting.fixed_point_closed_loop``: its report in the summary's
    ``fixed_point``; the LQR, or with --plan each hop planned in MuJoCo); logs one line."""
    from studies.optimal.closed_loop import closed_loop

    if args.fixed_point:
        from studies.optimal.shooting import fixed_point_closed_loop

        out = fixed_point_closed_loop(sol, args.hops, fixed_point_run(args), args.device, log)
        fp = out["summary"]["fixed_point"]["fixed_point"]
        log(f"  fixed point: {fp['worst_periodic_units']:.3f} units, {fp['power_w']:.4f} W")
    else:
        out = closed_loop(sol, args.hops, device=args.device, log=log)
    s = out["summary"]
    worst = ", ".join(f"{r:.2f}" for r in s["max_scaled_residual_per_hop"])
    log(
        f"closed loop in MuJoCo, {s['hops_run']} of {s['hops']} hops{' (fell)' if s['fell'] else ''}: "
        f"{s['mean_power_w']:.3f} W ({100 * s['excess_over_floor']:+.1f} % over the floor), "
        f"{s['periodic_hops']} hops within one unit; worst residual per hop [units]: {worst}"
    )
    return out


def hold(args: HoldArgs) -> tuple[Path, str]:
    """The hop on the tape, its MuJoCo replay, the policy's rollout (with --policy) and the closed loop: writes the
    record, draws the figure; returns the figure's path and ``energy_split``'s line on the replay's first hop."""
    from hopnewton.tools.optimal.figures import fig_optimal_hop
    from hopnewton.tools.optimal.floor_table import jsonable
    from hopnewton.tools.optimal.replay import replay

    sol, tape_out = load_hop(args.hop, args.device, flag="HOP")
    vx, z = sol.vx_cmd_m_s, sol.z_m
    rep = replay(sol, 1, args.device)
    policy = policy_trace(args, vx, z, sol.period_s) if args.policy is not None else None
    closed = closed_loop_check(sol, args, print)
    path = args.out / f"closed_loop_vx{vx:g}_z{z:g}.json"
    command = " ".join(["python -m studies.optimal.hold", *(sys.argv[1:] if args.argv is None else args.argv)])
    record = {"hop": str(args.hop), "command": command, **closed["summary"]}
    path.write_text(json.dumps(record, indent=1, default=jsonable))
    print(f"wrote {path}")
    label = f", policy {policy['mean_power_w']:.2f} W" if policy is not None else ""
    title = hop_title(sol, rep["hops"][0]["mean_power_w"], label)
    fig = fig_optimal_hop(tape_out, rep, title, args.out / f"optimal_hop_vx{vx:g}_z{z:g}.png", policy, closed)
    return fig, energy_split(rep, sol.n_ctrl * 10, policy)


def main(argv: list[str] | None = None) -> int:
    from hopnewton.util.cli import run_cli

    def body() -> None:
        import warp as wp

        from hopnewton.util.outputs import OutputError, check_output_dir, fresh_dir

        args = parse_args(argv)
        wp.config.log_level = wp.LOG_WARNING
        try:
            wp.get_device(args.device)
        except Exception as exc:  # Warp raises a bare RuntimeError for an unknown device
            raise OptimalError(f"--device {args.device}: {exc}") from None
        try:
            args.out = check_output_dir(args.out, args.overwrite) if args.out else fresh_dir(DEFAULT_OUT)
        except OutputError as exc:
            raise OptimalError(str(exc)) from None
        args.out.mkdir(parents=True, exist_ok=True)
        fig, summary = hold(args)
        print(summary)
        print(f"wrote {fig}")

    return run_cli(body, (OptimalError,))


if __name__ == "__main__":
    sys.exit(main())
