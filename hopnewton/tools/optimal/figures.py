"""The figure of an optimal hop: height, forward speed, pitch, total thrust and electrical power against time, for the
differentiable rollout, its MuJoCo replay and, if given, a policy's rollout at the same command."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hopnewton.eval.metrics import find_apexes
from hopnewton.physics.rotations import euler_zyx


def policy_hops(traj, env: int, period_s: float, hops: int) -> dict:
    """The last ``hops`` x ``period_s`` of a policy's Trajectory, from an apex (or, if it has none, the end), as 1-D
    traces at the control rate."""
    times, _ = find_apexes(traj, env)
    t = traj.t
    start = [a for a in times if a + hops * period_s <= t[-1]]
    t0 = start[-1] if start else t[-1] - hops * period_s
    k = (t >= t0 - 1e-9) & (t <= t0 + hops * period_s + 1e-9)
    kk = k[1:]  # step quantities (thrust, power) have one row fewer
    return {
        "t_s": t[k] - t0,
        "z": traj.pos_w[k, env, 2],
        "vx": traj.lin_vel_w[k, env, 0],
        "pitch": euler_zyx(traj.quat_w[k, env])[1],
        "t_step_s": t[1:][kk] - t0,
        "thrust_n": traj.thrust_n[kk, env].sum(-1),
        "p_elec_w": traj.p_elec_w[kk, env].sum(-1),
    }


def fig_optimal_hop(
    tape_out: dict, replay_out: dict, title: str, path: Path, policy: dict | None = None, closed: dict | None = None
) -> Path:
    """Five panels against time, over one period; ``tape_out`` from HopTape.readout, ``replay_out`` from replay.replay
    (its first hop; the open-loop replay drifts off in the later ones, which the JSON reports); ``closed`` from
    studies/optimal/closed_loop.py's closed_loop (its hops run on, drawn over the same period from the start)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(5, 1, figsize=(6.4, 7.6), sharex=True)
    first = replay_out["t_s"] <= tape_out["t_s"][-1] + 1e-9
    replay_out = {k: v[first] for k, v in replay_out.items() if isinstance(v, np.ndarray)}
    q, qd = tape_out["joint_q"], tape_out["joint_qd"]
    t_tape = tape_out["t_s"]
    pitch_tape = euler_zyx(q[:, [3, 4, 5, 6]])[1]
    t_step = t_tape[1:]
    series = [
        ("height z [m]", (t_tape, q[:, 2]), (replay_out["t_s"], replay_out["pos_w"][:, 2]), "z"),
        ("v_x [m/s]", (t_tape, qd[:, 0]), (replay_out["t_s"], replay_out["lin_vel_w"][:, 0]), "vx"),
        ("pitch [rad]", (t_tape, pitch_tape), (replay_out["t_s"], replay_out["pitch"]), "pitch"),
        ("thrust [N]", (t_step, tape_out["thrust_n"].sum(-1)), (replay_out["t_s"], replay_out["thrust_n"]), "thrust_n"),
        ("P_elec [W]", (t_step, tape_out["p_elec_w"].sum(-1)), (replay_out["t_s"], replay_out["p_elec_w"]), "p_elec_w"),
    ]
    for ax, (label, tape_xy, replay_xy, key) in zip(axes, series, strict=True):
        ax.plot(*replay_xy, color="0.55", lw=1.0, label="optimal, MuJoCo replay")
        ax.plot(*tape_xy, color="C0", lw=1.4, label="optimal, differentiable (Featherstone)")
        if policy is not None:
            x = policy["t_step_s"] if key in ("thrust_n", "p_elec_w") else policy["t_s"]
            ax.plot(x, policy[key], color="C3", lw=1.0, label="policy")
        if closed is not None:
            k = closed["t_s"] <= tape_out["t_s"][-1] + 1e-9
            y = {"z": closed["pos_w"][:, 2], "vx": closed["lin_vel_w"][:, 0]}.get(key, closed.get(key))
            ax.plot(closed["t_s"][k], y[k], color="C2", lw=0.9, ls="--", label="optimal, MuJoCo closed loop, hop 1")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    contact = replay_out["contact"] > 0
    for ax in axes:
        _shade(ax, replay_out["t_s"], contact)
    axes[0].legend(fontsize=7, loc="upper right")
    axes[-1].set_xlabel("time from the apex [s] (grey bands: stance in the replay)")
    axes[0].set_title(title.replace(": ", ":\n", 1), fontsize=8)
    return _save(fig, path)


def _save(fig, path: Path) -> Path:
    """Lay out, write (72 dpi, creating the folder) and close ``fig``; returns the path."""
    import matplotlib.pyplot as plt

    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=72)
    plt.close(fig)
    return path


def _shade(ax, t: np.ndarray, mask: np.ndarray) -> None:
    edges = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(int), [0]])))
    for a, b in zip(edges[::2], edges[1::2], strict=True):
        ax.axvspan(t[a], t[min(b, len(t) - 1)], color="0.9", zorder=0)


def fig_floor_grid(table: dict, path: Path) -> Path:
    """The floor against the commanded speed, one line per apex height; filled markers where the hop is periodic,
    open ones where the optimizer did not close it (those are not floors)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    heights = sorted({c["z_m"] for c in table["cells"]})
    for k, z in enumerate(heights):
        cells = sorted((c for c in table["cells"] if c["z_m"] == z), key=lambda c: c["vx_cmd_m_s"])
        v = np.array([c["vx_cmd_m_s"] for c in cells])
        p = np.array([c["floor_w"] for c in cells])
        ok = np.array([bool(c["feasible"]) for c in cells])
        ax.plot(v, p, color=f"C{k}", lw=0.8, alpha=0.5)
        ax.plot(v[ok], p[ok], "o", color=f"C{k}", label=f"apex {z:g} m")
        ax.plot(v[~ok], p[~ok], "o", mfc="none", color=f"C{k}")
    ax.set_xlabel("commanded v_x [m/s]")
    ax.set_ylabel("floor: mean electrical power [W]")
    ax.set_title("power floor over the command grid (open markers: not periodic, no floor)", fontsize=8)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    return _save(fig, path)
