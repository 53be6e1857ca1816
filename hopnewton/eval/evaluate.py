"""Evaluation behind ``scripts/evaluate.py``: deterministic rollouts, metrics.json, and the paper's figures.

One evaluation = one batched rollout of ``num_envs`` hoppers with per-env commands (v_x_cmd, z_tgt): one
command, a speed sweep, a command grid, or a command step at T (the last two in :mod:`hopnewton.eval.grid`),
no domain randomization unless asked, recorded at the control rate (100 Hz) from the env's device arrays.
The first ``transient_fraction`` (30 %, as the paper does) of the duration is discarded for the
steady-state metrics. Every scalar metric is reported per env and as the mean with a 95 % confidence
interval (Student t over envs); docs/EVALUATION.md defines every key of metrics.json and every figure.

Policies: an rsl-rl checkpoint ``model_*.pt`` (the actor is rebuilt with rsl-rl from the run's
config.json, so the weights are exactly that checkpoint's), an exported TorchScript ``policy.pt`` (with
its metadata.json), a run directory, or the built-in baselines ``zero`` (passive hopper, throttle 0) and
``hover`` (:class:`hopnewton.eval.baselines.HoverController`). All of them map the 18-D observation to
throttle; the env receives ``a = 2 throttle - 1``, the inverse of its action mapping.

Outputs in ``--out DIR``: ``metrics.json``, ``trajectory.npz`` (the recorded arrays, what ``--compare``
and the figures read), the figures as PNG, with ``--grid`` ``grid.md``, and with ``--compare`` ``comparison.md``.
The CLI checks ``--out`` (creatable, writable, empty unless ``--overwrite``), the duration and the size
(:func:`hopnewton.util.limits.check_num_envs`, with the host recording of every step) before anything runs.
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hopnewton.eval import grid
from hopnewton.eval.figures import (
    FIGURES,
    fig_efficiency_map,
    fig_kinematics,
    fig_pitch_phase,
    fig_power,
    fig_tracking,
    fig_vertical_phase,
)
from hopnewton.eval.metrics import (
    compute_metrics,
    fmt_summary,
    power_floor,
    summarize,
)
from hopnewton.eval.policies import (
    PolicySource,
    make_policy,
    resolve_policy,
)
from hopnewton.eval.rollout import (
    EvalError,
    ProgressBar,
    Trajectory,
    build_env_config,
    dampratio_to_restitution,
    make_env,
    rollout,
)
from hopnewton.eval.settings import (
    DEFAULT_VX,
    DEFAULT_Z,
    EvalArgs,
    check_args,
    check_size,
    control_steps,
    size_label,
)

# ------------------------------------------------------------------------------------------- arguments


# ---------------------------------------------------------------------------------------------- policies


# --------------------------------------------------------------------------------------------------- env


# ----------------------------------------------------------------------------------------------- rollout


# ----------------------------------------------------------------------------------------------- metrics


# ----------------------------------------------------------------------------------------------- figures


# ------------------------------------------------------------------------------------------- evaluation


def _default_command(value: float | None, default: float, rng: tuple[float, float] | None) -> float:
    if value is not None:
        return float(value)
    return float(np.clip(default, *rng)) if rng else default


def check_command(name: str, value: float, rng: tuple[float, float] | None, source: PolicySource, allow: bool) -> None:
    """Refuse (EvalError) or warn about a command outside the policy's training range."""
    if rng is None or rng[0] - 1e-9 <= value <= rng[1] + 1e-9:
        return
    msg = f"{name} {value:g} is outside the range policy {source.label} was trained on, [{rng[0]:g}, {rng[1]:g}]"
    if not allow:
        raise EvalError(f"{msg}; pass --allow-out-of-range to run it anyway")
    print(f"warning: {msg}", file=sys.stderr)


def single_command(args: EvalArgs, spec: str) -> tuple[PolicySource, float, float]:
    """The set-up that play and export_usd share with a single-command evaluation: the settings checked, the policy
    ``spec`` resolved, and its command (v_x,cmd, z_tgt): ``args.vx`` / ``args.z``, else the defaults clamped into the
    policy's training range, each refused (EvalError) or warned about outside that range."""
    check_args(args)
    source = resolve_policy(spec, args.task)
    vx = _default_command(args.vx, DEFAULT_VX, source.vx_range)
    z = _default_command(args.z, DEFAULT_Z, source.z_range)
    check_command("--vx", vx, source.vx_range, source, args.allow_out_of_range)
    check_command("--z", z, source.z_range, source, args.allow_out_of_range)
    return source, vx, z


def prepare(args: EvalArgs, source: PolicySource, num_envs: int, vx_range, z_range, record_body_q: bool | None):
    """The rollout set-up that evaluate, play and export_usd share: torch seeded, the env config for ``num_envs`` envs
    commanded within ``vx_range`` / ``z_range``, the control steps of ``args.duration_s``, the size checked with the
    host recording of those steps (``record_body_q``: with ``body_q``; None: nothing recorded on the host, no check),
    the env and the policy acting in it. Returns (env_cfg, num_steps, env, policy)."""
    import torch

    torch.manual_seed(args.seed)
    env_cfg = build_env_config(source, args, num_envs, vx_range, z_range)
    num_steps = control_steps(args.duration_s, env_cfg.sim.control_dt_s)
    if record_body_q is not None:
        check_size(num_envs, num_steps, args.device, record_body_q, size_label(args))
    env = make_env(env_cfg, args)
    return env_cfg, num_steps, env, make_policy(source, env)


@dataclass
class CommandPlan:
    """The per-env commands of one evaluation, checked against the policy's training ranges."""

    vx_env: np.ndarray
    """(N,) v_x,cmd [m/s] of the steady window (V1 with --step)."""
    z_env: np.ndarray
    """(N,) z_tgt [m]."""
    vx_focus: float | None
    """Command of the single-rollout figures (with --sweep the speed nearest --vx; None with --grid)."""
    z_focus: float | None
    vx_range: tuple[float, float]
    """Every v_x,cmd of the rollout, the step's V0 included (the env's command range)."""


def command_plan(args: EvalArgs, source: PolicySource) -> CommandPlan:
    """The commands of a single run, ``--sweep``, ``--grid`` or ``--step``; EvalError for one out of range."""

    def check(name, values, rng):
        for v in values:
            check_command(name, float(v), rng, source, args.allow_out_of_range)

    if args.grid:
        _, vx_env, z_env = grid.grid_commands(args.grid_speeds, args.grid_heights, args.trials)
        check("grid speed", args.grid_speeds, source.vx_range)
        check("grid height", args.grid_heights, source.z_range)
        return CommandPlan(vx_env, z_env, None, None, (float(vx_env.min()), float(vx_env.max())))
    z = _default_command(args.z, DEFAULT_Z, source.z_range)
    check_command("--z", z, source.z_range, source, args.allow_out_of_range)
    if args.sweep:
        speeds = [float(v) for v in args.sweep_speeds]
        check("sweep speed", speeds, source.vx_range)
        vx_env = np.repeat(speeds, args.trials)
        vx_focus = min(speeds, key=lambda v: abs(v - _default_command(args.vx, DEFAULT_VX, source.vx_range)))
        vx_range = (min(speeds), max(speeds))
    elif args.step is not None:
        v0, v1 = (float(v) for v in args.step)
        check("--step speed", (v0, v1), source.vx_range)
        vx_env, vx_focus, vx_range = np.full(args.num_envs, v1), v1, (min(v0, v1), max(v0, v1))
    else:
        vx = _default_command(args.vx, DEFAULT_VX, source.vx_range)
        check_command("--vx", vx, source.vx_range, source, args.allow_out_of_range)
        vx_env, vx_focus, vx_range = np.full(args.num_envs, vx), vx, (vx, vx)
    return CommandPlan(vx_env, np.full(len(vx_env), z), vx_focus, z, vx_range)


def evaluate(args: EvalArgs, source: PolicySource | None = None, record_body_q: bool = False) -> dict:
    """One evaluation (a single command, ``--sweep``, ``--grid`` or ``--step``) into ``args.out``.

    Returns the metrics dict (what metrics.json holds) plus ``"_trajectory"``, the :class:`Trajectory`.
    """
    check_args(args)
    source = source or resolve_policy(args.checkpoint or args.policy, args.task)
    plan = command_plan(args, source)
    z_range = (float(plan.z_env.min()), float(plan.z_env.max()))
    record_body_q = record_body_q or args.record is not None
    t_start = time.time()
    env_cfg, num_steps, env, policy = prepare(args, source, len(plan.vx_env), plan.vx_range, z_range, record_body_q)
    vx_cmd = plan.vx_env
    if args.step is not None:
        v0, v1 = args.step
        vx_cmd = grid.step_schedule(num_steps, env.control_dt, len(vx_cmd), v0, v1, args.step_time_s)
    bar = ProgressBar(num_steps, f"{source.label} ", enabled=args.progress)
    t_roll = time.time()
    traj = rollout(env, policy, num_steps, vx_cmd, plan.z_env, record_body_q, bar)
    t_done = time.time()
    metrics = write_outputs(args, source, traj, plan, env_cfg)
    metrics["timing_s"] = {
        "build": round(t_roll - t_start, 2),
        "rollout": round(t_done - t_roll, 2),
        "outputs": round(time.time() - t_done, 2),
    }
    if args.record is not None:
        from hopnewton.eval.render import RenderError, render_video

        t_video = time.time()
        try:
            frames = render_video(
                traj, env_cfg.sim.asset, args.record, args.record_fps, args.record_env, args.record_size
            )
        except RenderError as exc:
            raise EvalError(str(exc)) from None
        metrics["video"] = {"path": str(args.record), "frames": frames, "fps": args.record_fps, "env": args.record_env}
        metrics["timing_s"]["video"] = round(time.time() - t_video, 2)
    (args.out / "metrics.json").write_text(json.dumps(metrics, indent=1))
    metrics["_trajectory"] = traj
    return metrics


def write_outputs(args: EvalArgs, source: PolicySource, traj: Trajectory, plan: CommandPlan, env_cfg) -> dict:
    """metrics.json's content (returned, not written), trajectory.npz, grid.md and the figures, into ``args.out``."""
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    duration = traj.num_steps * traj.dt
    frac = args.transient_fraction
    if args.step is not None:  # the steady window is the response to the step: from the step to the end
        t_step = grid.step_index(traj.dt, args.step_time_s) * traj.dt
        frac = t_step / duration
    t0 = frac * duration
    metrics: dict = {
        "policy": {"label": source.label, "kind": source.kind, "task": source.task, "path": str(source.path or "")},
        "command": {"vx": None if args.sweep else plan.vx_focus, "z": plan.z_focus},
        "settings": {
            "num_envs": traj.num_envs,
            "duration_s": duration,
            "control_dt_s": traj.dt,
            "seed": args.seed,
            "device": args.device,
            "transient_fraction": frac,
            "steady_window_s": [t0, duration],
            "randomize": args.randomize,
            "mass_scale": traj.mass_scale.tolist(),
            "contact_dampratio": traj.contact_dampratio.tolist(),
            "restitution_nominal": [dampratio_to_restitution(d) for d in traj.contact_dampratio],
            "mass_kg": traj.mass_kg.tolist(),
            "v_x_cmd": [float(v) for v in plan.vx_env],
            "z_tgt": [float(z) for z in plan.z_env],
            "init": {
                "z_range_m": list(env_cfg.init_z_range),
                "vz_range_m_s": list(env_cfg.init_vz_range),
                "tilt_rad": env_cfg.init_tilt_rad,
                "yaw_rad": env_cfg.init_yaw_rad,
                "rate_rad_s": env_cfg.init_rate_rad_s,
                "vx_fraction": list(env_cfg.init_vx_fraction),
            },
        },
    }
    metrics.update(compute_metrics(traj, frac))
    figures = []
    if args.sweep:
        groups = {}
        for v in args.sweep_speeds:
            envs = np.flatnonzero(np.isclose(plan.vx_env, v))
            groups[float(v)] = {"envs": envs, "metrics": compute_metrics(traj, frac, envs)}
        metrics["sweep"] = {f"{v:g}": g["metrics"] for v, g in groups.items()}
    if args.grid:
        cells, _, _ = grid.grid_commands(args.grid_speeds, args.grid_heights, args.trials)
        n = args.trials
        cell_metrics = [compute_metrics(traj, frac, np.arange(c * n, (c + 1) * n)) for c in range(len(cells))]
        summary = [grid.cell_summary(v, z, m) for (v, z), m in zip(cells, cell_metrics, strict=True)]
        metrics["grid"] = {
            "speeds": [float(v) for v in args.grid_speeds],
            "heights": [float(z) for z in args.grid_heights],
            "trials": n,
            "cells": [{"vx_cmd": v, "z_tgt": z, "metrics": m} for (v, z), m in zip(cells, cell_metrics, strict=True)],
        }
        metrics["grid_summary"] = {"targets": grid.grid_targets(), "cells": summary}
        metrics["grid_cells_met"] = int(sum(c["ok"] for c in summary))
        header = (
            f"Command grid of {source.label}: {n} envs per cell x {duration:g} s, steady window from {t0:g} s; "
            f"targets: abs(v_x mean - v_x,cmd) <= {grid.VX_TOL:g} m/s ({grid.VX_TOL_FAST:g} at "
            f"{grid.FAST_SPEED:g} m/s), apex error <= {grid.APEX_TOL:g} m, no falls, hop frequency >= "
            f"{grid.MIN_HOP_HZ:g} Hz. Means over the cell's envs.\n\n"
        )
        (out / "grid.md").write_text(header + grid.grid_table(summary))
        if args.figures:
            title = f"Command grid, {n} envs per cell ({source.label}); hatched / red: misses its target or falls"
            grid.fig_grid(summary, args.grid_speeds, args.grid_heights, out / FIGURES["grid"], title)
            figures.append(FIGURES["grid"])
    if args.step is not None:
        v0, v1 = (float(v) for v in args.step)
        settle = grid.step_settle_times(traj.t, traj.lin_vel_w[:, :, 0], traj.done, v1, t_step)
        metrics["step"] = {
            "v0": v0,
            "v1": v1,
            "t_step": t_step,
            "window_s": grid.SETTLE_WINDOW_S,
            "tolerance_m_s": grid.SETTLE_TOL,
            "settle_time_s": summarize(settle),
            "settled": [s is not None for s in settle],
        }
        if args.figures:
            title = (
                f"Command step {v0:g} -> {v1:g} m/s at {t_step:g} s, {traj.num_envs} envs ({source.label}, "
                f"z_tgt {plan.z_focus:g} m)"
            )
            grid.fig_step(traj.t, traj.lin_vel_w[:, :, 0], traj.v_x_cmd[:, 0], t_step, settle, out / FIGURES["step"],
                          title)  # fmt: skip
            figures.append(FIGURES["step"])
    traj.save(out / "trajectory.npz")
    if args.figures and not args.grid:  # a grid's cells share no one command: it draws grid.png only
        vx_focus, z = plan.vx_focus, plan.z_focus
        focus_envs = np.flatnonzero(np.isclose(plan.vx_env, vx_focus))
        rep = int(focus_envs[0])
        focus_metrics = compute_metrics(traj, frac, focus_envs) if args.sweep else metrics
        p_rep = focus_metrics["mean_power_w"]["per_env"][0]
        head = f"{source.label}: v_x,cmd {vx_focus:g} m/s, z_tgt {z:g} m"
        if args.step is not None:
            head = f"{source.label}: v_x,cmd {args.step[0]:g} -> {args.step[1]:g} m/s at {t0:g} s, z_tgt {z:g} m"
        fig_kinematics(traj, rep, t0, out / FIGURES["kinematics"], f"Kinematics, env {rep}\n{head}")
        fig_vertical_phase(
            traj, rep, t0, out / FIGURES["vertical_phase"], f"Vertical phase portrait, env {rep}\n{head}"
        )
        fig_power(traj, rep, t0, p_rep, out / FIGURES["power"], f"Electrical power, env {rep}\n{head}")
        fig_efficiency_map(
            traj,
            t0,
            out / FIGURES["efficiency_map"],
            f"Actuator efficiency map and steady operating points\n{source.label}",
            env_cfg.motor,
        )
        n_cycles = fig_pitch_phase(
            traj, focus_envs, t0, out / FIGURES["pitch_phase"], f"Pitch phase portrait, {len(focus_envs)} envs\n{head}"
        )
        metrics["pitch_cycles"] = n_cycles
        figures += [FIGURES[k] for k in ("kinematics", "vertical_phase", "power", "efficiency_map", "pitch_phase")]
        if args.sweep:
            fig_tracking(
                traj,
                [float(v) for v in args.sweep_speeds],
                groups,
                t0,
                out / FIGURES["tracking"],
                f"Tracking across speeds, {args.trials} trials each ({source.label}, z_tgt {z:g} m)",
            )
            figures.append(FIGURES["tracking"])
    metrics["figures"] = figures
    return metrics


# ------------------------------------------------------------------------------------------- the summary


def summary_line(metrics: dict) -> str:
    def g(key, digits=2):
        return fmt_summary(metrics[key], digits)

    apex = metrics["apex_height_mean"]
    n_envs = len(apex["per_env"])
    # an env with no apex (it hovers, or never came down) has none to average: say how many the apex numbers cover
    apex_envs = f", {apex['n']} of {n_envs} envs" if apex["n"] < n_envs else ""
    command, p_mean = metrics.get("command", {}), metrics["mean_power_w"]["mean"]
    floor = power_floor(command.get("vx"), command.get("z"))
    floor_text = f", {p_mean / floor:.1f} x the floor {floor:.2f} W" if floor and p_mean is not None else ""
    return (
        f"power {g('mean_power_w')} W{floor_text} "
        f"(flight {g('mean_power_flight_w')}, stance {g('mean_power_stance_w')}) | "
        f"v_x {g('vx_mean')} m/s (RMS err {g('vx_rms_error', 3)}) | z RMS err {g('z_rms_error', 3)} m | "
        f"apex {g('apex_height_mean', 3)} m (err {g('apex_height_error', 3)}{apex_envs}) | "
        f"hops {g('hop_frequency_hz')} Hz | "
        f"drift {g('lateral_drift_m', 3)} m ({g('drift_per_5m', 3)} per 5 m) | "
        f"heading {g('heading_change_rad', 3)} rad | falls {int(sum(metrics['falls']['per_env']))}"
    )


def mode_summary_line(metrics: dict, out: Path) -> str | None:
    """The one-line result of ``--grid`` (cells meeting all targets, grid.md) or ``--step`` (settle time); else None."""
    if "grid_summary" in metrics:
        cells = metrics["grid_summary"]["cells"]
        return (
            f"grid: {metrics['grid_cells_met']} of {len(cells)} cells meet all targets "
            f"(v_x, apex, no falls, hops); table in {out / 'grid.md'}"
        )
    if "step" in metrics:
        st = metrics["step"]
        return (
            f"step {st['v0']:g} -> {st['v1']:g} m/s at {st['t_step']:g} s: "
            f"settle time {fmt_summary(st['settle_time_s'], 2)} s "
            f"({sum(st['settled'])} of {len(st['settled'])} envs settled)"
        )
    return None


def report_lines(metrics: dict, out: Path) -> list[str]:
    """What ``scripts/evaluate.py`` prints after an evaluation into ``out`` (the reproduce worker too): the summary,
    the grid's or the step's result, the files written and the video."""
    lines = [f"[hopnewton] {metrics['policy']['label']}: {summary_line(metrics)}"]
    mode_line = mode_summary_line(metrics, out)
    if mode_line:
        lines.append(f"[hopnewton] {mode_line}")
    lines.append(f"[hopnewton] wrote {out / 'metrics.json'} and {len(metrics['figures'])} figures")
    if "video" in metrics:
        v = metrics["video"]
        lines.append(f"[hopnewton] wrote {v['path']}: env {v['env']}, {v['frames']} frames at {v['fps']:g} fps")
    return lines
