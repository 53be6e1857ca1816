"""The paper's figures of a trajectory (kinematics, vertical phase portrait, power, motor efficiency map, pitch phase
portrait), the tracking figure of a sweep, and the comparison figures."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from hopnewton import G
from hopnewton.eval.metrics import find_apexes, pitch_and_rate, stance_steps, t975
from hopnewton.eval.rollout import Trajectory

PHASE_POINTS = 100  # samples per normalized hop cycle


FIGURES = {
    "kinematics": "kinematics.png",
    "vertical_phase": "vertical_phase.png",
    "power": "power.png",
    "efficiency_map": "efficiency_map.png",
    "pitch_phase": "pitch_phase.png",
    "tracking": "tracking.png",  # --sweep only
    "grid": "grid.png",  # --grid only
    "step": "step.png",  # --step only
    "power_comparison": "power_comparison.png",  # --compare only
    "pitch_phase_comparison": "pitch_phase_comparison.png",  # --compare only
}


def efficiency_map(omega: np.ndarray, tau: np.ndarray, cfg=None) -> np.ndarray:
    """eta = P_mech / P_elec of the motor at speed ``omega`` [rad/s] and load torque ``tau`` [N m] (any shapes).

    Eq. (2)-(3) with the load torque free instead of tied to the propeller (tau = K_m omega^2):
    I_a = tau / K_t + I_static + D_v omega, P_elec = I_a^2 R + tau omega + (I_static + D_v omega) omega K_t.
    On the load curve it equals ``motor_power_from_omega(omega)["efficiency"]``.
    """
    from hopnewton.physics.motor import MotorConfig

    cfg = cfg or MotorConfig()
    omega, tau = np.broadcast_arrays(np.asarray(omega, np.float64), np.asarray(tau, np.float64))
    loss = cfg.i_static + cfg.d_v * omega
    current = tau / cfg.k_t + loss
    p_mech = tau * omega
    p_elec = current**2 * cfg.r_total + p_mech + loss * omega * cfg.k_t
    return np.divide(p_mech, p_elec, out=np.zeros_like(p_elec), where=p_elec > 0)


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _break_at_resets(traj: Trajectory, env: int, *series: np.ndarray) -> list[np.ndarray]:
    """Copies of state series (K + 1,) with a NaN before every post-reset row, so lines do not join a reset."""
    cut = np.flatnonzero(traj.done[:, env]) + 1
    return [np.insert(np.asarray(y, np.float64), cut, np.nan) for y in series]


def _shade_stance(ax, t: np.ndarray, contact: np.ndarray, label: bool = True) -> None:
    ax.fill_between(
        t,
        0,
        1,
        where=contact != 0,
        step="post",
        transform=ax.get_xaxis_transform(),
        color="0.85",
        lw=0,
        label="stance" if label else None,
    )


def _mark_transient(ax, t0: float) -> None:
    ax.axvline(t0, color="0.4", ls=":", lw=1)


def fig_kinematics(traj: Trajectory, env: int, t0: float, path: Path, title: str) -> None:
    plt = _plt()
    t = traj.t
    pitch, _ = pitch_and_rate(traj)
    fig, axes = plt.subplots(3, 1, figsize=(7.5, 6.5), sharex=True)
    rows = (
        (traj.pos_w[:, env, 2], traj.z_tgt[:, env], "z [m]", "z_tgt"),
        (traj.lin_vel_w[:, env, 0], traj.v_x_cmd[:, env], "v_x [m/s]", "v_x,cmd"),
        (np.degrees(pitch[:, env]), None, "pitch θ_y [deg]", None),
    )
    for i, (ax, (y, ref, ylabel, ref_label)) in enumerate(zip(axes, rows, strict=True)):
        _shade_stance(ax, t, traj.contact[:, env], label=i == 0)
        ax.plot(t, y, color="tab:red", lw=1.3)
        if ref is not None:
            ax.plot(t, ref, color="k", ls="--", lw=1, label=ref_label)
        _mark_transient(ax, t0)
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
    apex_t, apex_h = find_apexes(traj, env)
    axes[0].plot(apex_t, apex_h, "v", color="tab:red", ms=4, label="apex")
    for j, tf in enumerate(traj.t[1:][traj.terminated[:, env] != 0]):
        for ax in axes:
            ax.axvline(tf, color="tab:purple", lw=1.2, label="fall (reset)" if j == 0 and ax is axes[0] else None)
    for ax in axes[:2]:
        ax.legend(loc="upper right", fontsize=8)
    axes[-1].set_xlabel("time [s]")
    axes[0].set_title(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def fig_vertical_phase(traj: Trajectory, env: int, t0: float, path: Path, title: str) -> None:
    plt = _plt()
    t = traj.t
    z, vz = traj.pos_w[:, env, 2], traj.lin_vel_w[:, env, 2]
    steady = t >= t0
    fig, ax = plt.subplots(figsize=(6, 5))
    zl, vzl = _break_at_resets(traj, env, z, vz)
    steady_l = _break_at_resets(traj, env, steady.astype(float))[0] > 0.5
    ax.plot(np.where(steady_l, np.nan, zl), vzl, color="0.7", lw=0.8, label=f"transient (t < {t0:.1f} s)")
    sc = ax.scatter(z[steady], vz[steady], c=t[steady], s=3, cmap="Reds", vmin=t0 - 0.3 * (t[-1] - t0))
    ax.plot(np.where(steady_l, zl, np.nan), vzl, color="tab:red", lw=0.6, alpha=0.6)
    td = np.flatnonzero(traj.touchdown[:, env]) + 1
    td = td[t[td] >= t0]
    ax.plot(z[td], vz[td], "kx", ms=5, label="touchdown")
    ax.axvline(traj.z_tgt[0, env], color="k", ls="--", lw=0.8, label="z_tgt")
    fig.colorbar(sc, ax=ax, label="time [s]")
    ax.set_xlabel("z [m]")
    ax.set_ylabel("dz/dt [m/s]")
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def fig_power(traj: Trajectory, env: int, t0: float, mean_power: float | None, path: Path, title: str) -> None:
    plt = _plt()
    t_end = traj.t[1:]
    p = traj.p_elec_w[:, env].sum(-1)
    energy = np.cumsum(p) * traj.dt
    fig, ax = plt.subplots(figsize=(7.5, 4))
    _shade_stance(ax, traj.t, traj.contact[:, env])
    ax.plot(t_end, p, color="tab:red", lw=1.0, label="P_elec (4 motors)")
    if mean_power is not None:
        ax.hlines(mean_power, t0, t_end[-1], color="tab:red", ls="--", lw=1.2, label=f"steady mean {mean_power:.2f} W")
    _mark_transient(ax, t0)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("electrical power [W]")
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax2 = ax.twinx()
    ax2.plot(t_end, energy, color="k", lw=1.2, label="cumulative energy")
    ax2.set_ylabel("energy [J]")
    ax2.set_ylim(bottom=0)
    lines = ax.get_legend_handles_labels()
    lines2 = ax2.get_legend_handles_labels()
    ax.legend(lines[0] + lines2[0], lines[1] + lines2[1], fontsize=8, loc="upper left")
    ax.set_title(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def fig_efficiency_map(traj: Trajectory, t0: float, path: Path, title: str, motor=None) -> None:
    """eta(omega, tau) contour, the propeller load curve, and the steady operating points of every rotor.

    Below the map, the distribution of rotor speed over the steady stance and flight steps (the operating
    envelope along the load curve the points lie on).
    """
    from hopnewton.physics.motor import MotorConfig, efficiency_peak, motor_power

    plt = _plt()
    cfg = motor or MotorConfig()
    w = np.linspace(1.0, cfg.omega_max, 300)
    tau_max = 1.35 * cfg.k_m * cfg.omega_max**2
    tau = np.linspace(0.0, tau_max, 300)
    ww, tt = np.meshgrid(w, tau)
    eta = efficiency_map(ww, tt, cfg)
    fig, (ax, hist) = plt.subplots(
        2, 1, figsize=(7.5, 6.5), sharex=True, gridspec_kw={"height_ratios": [4, 1.2]}, layout="constrained"
    )
    cs = ax.contourf(ww, tt * 1e3, eta, levels=np.linspace(0, 0.8, 17), cmap="viridis", extend="max")
    ax.contour(ww, tt * 1e3, eta, levels=[0.5, 0.6, 0.62], colors="w", linewidths=0.5, alpha=0.7)
    fig.colorbar(cs, ax=ax, label="η = P_mech / P_elec", pad=0.01)
    ax.plot(w, cfg.k_m * w**2 * 1e3, color="w", lw=1.0, ls="--", label="propeller load τ = K_m ω²", zorder=2)
    steady = traj.t[1:] > t0
    stance = stance_steps(traj) & steady[:, None]
    flight = traj.omega_rad_s[~stance & steady[:, None]].ravel()
    omega = traj.omega_rad_s[stance]  # (M, 4)
    vcmd = np.repeat(traj.v_x_cmd[1:][stance][:, None], 4, axis=1)
    if flight.size:
        ax.scatter(flight, cfg.k_m * flight**2 * 1e3, s=10, color="0.75", alpha=0.5, edgecolors="none",
                   label="flight operating points", zorder=3)  # fmt: skip
    if omega.size:
        sc = ax.scatter(omega.ravel(), cfg.k_m * omega.ravel() ** 2 * 1e3, c=vcmd.ravel(), cmap="autumn", s=22,
                        edgecolors="k", linewidths=0.3, label="stance operating points", zorder=4, vmin=0.0,
                        vmax=max(2.0, vcmd.max()))  # fmt: skip
        fig.colorbar(sc, ax=hist, label="v_x,cmd [m/s]", pad=0.01)
    peak = efficiency_peak(cfg)
    ax.plot(peak["omega"], cfg.k_m * peak["omega"] ** 2 * 1e3, "w*", ms=13, mec="k", zorder=5,
            label=f"η max {peak['efficiency']:.3f} at {peak['omega']:.0f} rad/s")  # fmt: skip
    hover_w = float(motor_power(traj.mass_kg.mean() * G / 4, cfg)["omega"])
    ax.plot(hover_w, cfg.k_m * hover_w**2 * 1e3, "wo", ms=8, mec="k", zorder=5, label=f"hover {hover_w:.0f} rad/s")
    ax.set_xlim(0, cfg.omega_max)
    ax.set_ylim(0, tau_max * 1e3)
    ax.set_ylabel("load torque τ [mN m]")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7, loc="upper left")
    bins = np.linspace(0, cfg.omega_max, 60)
    if flight.size:
        hist.hist(flight, bins=bins, color="0.6", alpha=0.7, density=True, label="flight")
    if omega.size:
        hist.hist(omega.ravel(), bins=bins, color="tab:orange", alpha=0.8, density=True, histtype="stepfilled",
                  label="stance")  # fmt: skip
    hist.axvline(peak["omega"], color="k", ls=":", lw=1)
    hist.set_yticks([])
    hist.set_ylabel("density")
    hist.set_xlabel("rotor speed ω [rad/s]")
    if flight.size or omega.size:
        hist.legend(fontsize=7, loc="upper left")
    fig.savefig(path, dpi=120)
    plt.close(fig)


def hop_cycles(traj: Trajectory, envs, t0: float, points: int = PHASE_POINTS) -> np.ndarray:
    """(C, points, 2) pitch and pitch rate over each steady hop cycle (touchdown to touchdown), phase-normalized."""
    pitch, rate = pitch_and_rate(traj)
    t = traj.t
    cycles = []
    phase = np.linspace(0.0, 1.0, points, endpoint=False)
    for env in envs:
        td = np.flatnonzero(traj.touchdown[:, env]) + 1
        td = td[t[td] >= t0]
        resets = np.flatnonzero(traj.done[:, env]) + 1
        for a, b in zip(td[:-1], td[1:], strict=True):
            if b - a < 3 or np.any((resets > a) & (resets <= b)):
                continue
            s = (t[a : b + 1] - t[a]) / (t[b] - t[a])
            cycles.append(
                np.stack([np.interp(phase, s, pitch[a : b + 1, env]), np.interp(phase, s, rate[a : b + 1, env])], -1)
            )
    return np.array(cycles).reshape(-1, points, 2)


def _band_mask(mean: np.ndarray, half: np.ndarray, xg: np.ndarray, yg: np.ndarray) -> np.ndarray:
    """Union of the axis-aligned ellipses (mean_j, half_j) over phase points j, rasterized on the grid."""
    mask = np.zeros(xg.shape, bool)
    hx = np.maximum(half[:, 0], 1e-9)
    hy = np.maximum(half[:, 1], 1e-9)
    for (mx, my), ax_, ay_ in zip(mean, hx, hy, strict=True):
        mask |= ((xg - mx) / ax_) ** 2 + ((yg - my) / ay_) ** 2 <= 1.0
    return mask


def draw_pitch_cycles(ax, cycles: np.ndarray, color: str, label: str) -> None:
    """Mean cycle (solid) and the 95 % band of the cycle-to-cycle distribution (mean +- 1.96 std per phase)."""
    if len(cycles) == 0:
        return
    deg = np.degrees(cycles)
    mean = deg.mean(0)
    half = 1.96 * deg.std(0, ddof=1) if len(deg) > 1 else np.zeros_like(mean)
    closed = np.vstack([mean, mean[:1]])
    if len(deg) > 1:
        lo = (mean - half).min(0)
        hi = (mean + half).max(0)
        pad = 0.05 * (hi - lo + 1e-6)
        xs = np.linspace(lo[0] - pad[0], hi[0] + pad[0], 300)
        ys = np.linspace(lo[1] - pad[1], hi[1] + pad[1], 300)
        xg, yg = np.meshgrid(xs, ys)
        mask = _band_mask(mean, half, xg, yg)
        ax.contourf(xg, yg, mask.astype(float), levels=[0.5, 1.5], colors=[color], alpha=0.25)
    ax.plot(closed[:, 0], closed[:, 1], color=color, lw=2, label=f"{label}: mean of {len(deg)} cycles")
    ax.plot(mean[0, 0], mean[0, 1], "o", color=color, ms=5)


def fig_pitch_phase(traj: Trajectory, envs, t0: float, path: Path, title: str) -> int:
    plt = _plt()
    cycles = hop_cycles(traj, envs, t0)
    fig, ax = plt.subplots(figsize=(6, 5))
    if len(cycles) >= 1:
        for c in np.degrees(cycles):
            ax.plot(c[:, 0], c[:, 1], color="tab:red", lw=0.3, alpha=0.25)
        draw_pitch_cycles(ax, cycles, "tab:red", "policy")
        ax.legend(fontsize=8, loc="upper right", title="shaded: 95 % band; dot: touchdown", title_fontsize=7)
    else:
        pitch, rate = pitch_and_rate(traj)
        steady = traj.t >= t0
        ax.plot(np.degrees(pitch[steady, envs[0]]), np.degrees(rate[steady, envs[0]]), color="0.5", lw=0.8)
        ax.text(
            0.5, 0.95, "no complete hop cycles: raw steady trajectory", transform=ax.transAxes, ha="center", fontsize=8
        )
    ax.set_xlabel("pitch θ_y [deg]")
    ax.set_ylabel("dθ_y/dt [deg/s]")
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return len(cycles)


def fig_tracking(traj: Trajectory, speeds, groups: dict, t0: float, path: Path, title: str) -> None:
    """Tracking across commanded speeds: v_x(t) and apexes per speed, steady means with 95 % CIs."""
    plt = _plt()
    t = traj.t
    colors = plt.get_cmap("plasma")(np.linspace(0.05, 0.85, len(speeds)))
    fig, axes = plt.subplots(2, 2, figsize=(11, 7))
    (a_v, a_z), (s_v, s_z) = axes
    any_apex = any(len(find_apexes(traj, int(i))[0]) for v in speeds for i in groups[v]["envs"])
    for v, c in zip(speeds, colors, strict=True):
        envs = groups[v]["envs"]
        for ax, y in ((a_v, traj.lin_vel_w[:, envs, 0]), (a_z, None if any_apex else traj.pos_w[:, envs, 2])):
            if y is None:
                continue
            m = y.mean(1)
            half = t975(len(envs) - 1) * y.std(1, ddof=1) / math.sqrt(len(envs)) if len(envs) > 1 else 0 * m
            ax.plot(t, m, color=c, lw=1.2, label=f"{v:g} m/s")
            ax.fill_between(t, m - half, m + half, color=c, alpha=0.25, lw=0)
        a_v.axhline(v, color=c, ls="--", lw=0.8)
        if any_apex:
            for i in envs:
                at, ah = find_apexes(traj, int(i))
                a_z.plot(at, ah, ".", color=c, ms=3)
    z_tgt = float(traj.z_tgt[0, 0])
    a_z.axhline(z_tgt, color="k", ls="--", lw=1, label="z_tgt")
    for ax in (a_v, a_z):
        _mark_transient(ax, t0)
        ax.set_xlabel("time [s]")
        ax.set_xlim(0, t[-1])
        ax.grid(alpha=0.3)
    a_v.set_ylabel("v_x [m/s] (mean, 95 % CI over trials)")
    a_z.set_ylabel("apex height [m] (every hop)" if any_apex else "z [m] (no apexes: mean, 95 % CI)")
    a_v.legend(fontsize=8, ncol=2)
    a_z.legend(fontsize=8)

    def errbar(ax, key, ref, ylabel):
        for v, c in zip(speeds, colors, strict=True):
            s = groups[v]["metrics"][key]
            if s["mean"] is None:
                continue
            lo, hi = s["ci95"]
            ax.errorbar([v], [s["mean"]], yerr=[[s["mean"] - lo], [hi - s["mean"]]], fmt="o", color=c, capsize=4)
        ax.plot(speeds, ref, "k--", lw=1, label="command")
        ax.set_xlabel("commanded v_x [m/s]")
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)

    errbar(s_v, "vx_mean", list(speeds), "steady v_x [m/s] (mean, 95 % CI)")
    if any_apex:
        errbar(s_z, "apex_height_mean", [z_tgt] * len(speeds), "steady apex height [m] (mean, 95 % CI)")
    else:
        errbar(s_z, "z_mean", [z_tgt] * len(speeds), "steady mean z [m] (no apexes; mean, 95 % CI)")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


PAPER_COLORS = ("tab:red", "tab:blue", "tab:green", "tab:orange", "tab:purple", "tab:brown", "tab:gray")


def fig_power_comparison(runs: list[tuple[str, dict, Trajectory]], path: Path) -> None:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(8, 4))
    for (label, m, traj), color in zip(runs, PAPER_COLORS * 3, strict=False):
        t0 = m["settings"]["steady_window_s"][0]
        t_end = traj.t[1:]
        steady = t_end > t0
        p = traj.p_elec_w[:, 0].sum(-1)
        ax.plot(t_end[steady] - t0, p[steady], color=color, lw=0.9, label=f"{label}")
        mean = m["mean_power_w"]["mean"]
        if mean is not None:
            ax.axhline(mean, color=color, ls="--", lw=1.2, label=f"{label} mean {mean:.2f} W")
    ax.set_xlabel("time in the steady-state window [s]")
    ax.set_ylabel("electrical power, 4 motors [W]")
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncol=2, loc="upper right")
    ax.set_title("Power comparison (env 0 of each run; dashed: steady mean over all envs)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def fig_pitch_comparison(runs: list[tuple[str, dict, Trajectory]], path: Path) -> None:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6, 5))
    for (label, m, traj), color in zip(runs, PAPER_COLORS * 3, strict=False):
        t0 = m["settings"]["steady_window_s"][0]
        draw_pitch_cycles(ax, hop_cycles(traj, range(traj.num_envs), t0), color, label)
    ax.set_xlabel("pitch θ_y [deg]")
    ax.set_ylabel("dθ_y/dt [deg/s]")
    ax.set_title("Pitch phase portraits: mean cycle and 95 % band", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
