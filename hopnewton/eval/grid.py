"""The command grid (``--grid``) and the command step (``--step``) of ``scripts/evaluate.py``.

Plain NumPy on host arrays and metrics dicts, so it imports nothing of :mod:`hopnewton.eval.evaluate` (which
calls it): the grid's commands, per-cell targets, ``grid.md`` and ``grid.png``; the step's command
schedule, settle times and ``step.png``. docs/EVALUATION.md defines every key and figure.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hopnewton.eval.settings import MIN_HOP_HZ

VX_TOL = 0.1  # |vx_mean - v_x,cmd| target of a cell [m/s]
VX_TOL_FAST = 0.15  # ... at v_x,cmd >= FAST_SPEED
FAST_SPEED = 2.0
APEX_TOL = 0.05  # apex_height_error target [m]
SETTLE_WINDOW_S = 0.5  # about one hop: the sliding average of v_x a settle time is judged on
SETTLE_TOL = 0.1  # [m/s]


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


# --------------------------------------------------------------------------------------------------- grid


def grid_commands(
    speeds: tuple[float, ...], heights: tuple[float, ...], trials: int
) -> tuple[list[tuple[float, float]], np.ndarray, np.ndarray]:
    """Cells (v_x,cmd, z_tgt), speed-major, and the per-env commands (C trials,) of one batched rollout.

    Cell ``c`` owns envs ``c * trials .. (c + 1) * trials - 1``.
    """
    cells = [(float(v), float(z)) for v in speeds for z in heights]
    vx_env = np.repeat([v for v, _ in cells], trials).astype(np.float64)
    z_env = np.repeat([z for _, z in cells], trials).astype(np.float64)
    return cells, vx_env, z_env


def vx_tolerance(vx_cmd: float) -> float:
    """The cell's allowed |vx_mean - v_x,cmd| [m/s]: 0.1, or 0.15 at 2 m/s and above."""
    return VX_TOL_FAST if vx_cmd >= FAST_SPEED - 1e-9 else VX_TOL


def cell_summary(vx_cmd: float, z_tgt: float, metrics: dict) -> dict:
    """The compact line of one cell from its ``compute_metrics`` dict: means, falls and the four targets."""

    def mean(key):
        return metrics[key]["mean"]

    vx_mean, apex_err, hop_hz = mean("vx_mean"), mean("apex_height_error"), mean("hop_frequency_hz")
    falls = int(sum(f for f in metrics["falls"]["per_env"] if f is not None))
    vx_err = abs(vx_mean - vx_cmd) if vx_mean is not None else None
    out = {
        "vx_cmd": vx_cmd,
        "z_tgt": z_tgt,
        "mean_power_w": mean("mean_power_w"),
        "vx_mean": vx_mean,
        "vx_abs_error": vx_err,
        "apex_height_error": apex_err,
        "falls": falls,
        "hop_frequency_hz": hop_hz,
        "drift_per_5m": mean("drift_per_5m"),
        "vx_ok": vx_err is not None and vx_err <= vx_tolerance(vx_cmd) + 1e-12,
        "apex_ok": apex_err is not None and apex_err <= APEX_TOL + 1e-12,
        "no_falls": falls == 0,
        "hops": hop_hz is not None and hop_hz >= MIN_HOP_HZ - 1e-12,
    }
    out["ok"] = out["vx_ok"] and out["apex_ok"] and out["no_falls"] and out["hops"]
    from hopnewton.eval.metrics import power_floor

    # the cell's power floor (docs/optimal_floor.json; None where no periodic hop was found) and the ratio to it
    out["floor_w"] = power_floor(vx_cmd, z_tgt)
    p = out["mean_power_w"]
    out["floor_ratio"] = p / out["floor_w"] if out["floor_w"] and p is not None else None
    return out


def _num(x: float | None, digits: int) -> str:
    return "-" if x is None else f"{x:.{digits}f}"


def grid_targets() -> dict:
    """The targets a cell is judged on (``grid_summary["targets"]``)."""
    return {
        "vx_tol_m_s": VX_TOL,
        "vx_tol_fast_m_s": VX_TOL_FAST,
        "fast_speed_m_s": FAST_SPEED,
        "apex_tol_m": APEX_TOL,
        "min_hop_hz": MIN_HOP_HZ,
    }


def grid_table(summary: list[dict], header: str = "") -> str:
    """``grid.md``: one Markdown row per cell (:func:`cell_summary`), the targets as yes / **no**."""

    def ok(flag: bool) -> str:
        return "yes" if flag else "**no**"

    lines = [
        "| v_x,cmd [m/s] | z_tgt [m] | mean power [W] | floor [W] | x floor | v_x mean [m/s] "
        "| abs(v_x mean - cmd) [m/s] | apex error [m] | hop freq [Hz] | falls | drift per 5 m [m] "
        "| v_x ok | apex ok | no falls | hops | all |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for c in summary:
        lines.append(
            f"| {c['vx_cmd']:g} | {c['z_tgt']:g} | {_num(c['mean_power_w'], 2)} | {_num(c.get('floor_w'), 3)} | "
            f"{_num(c.get('floor_ratio'), 1)} | {_num(c['vx_mean'], 3)} | "
            f"{_num(c['vx_abs_error'], 3)} | {_num(c['apex_height_error'], 3)} | {_num(c['hop_frequency_hz'], 2)} | "
            f"{c['falls']} | {_num(c['drift_per_5m'], 3)} | "
            + " | ".join(ok(c[k]) for k in ("vx_ok", "apex_ok", "no_falls", "hops", "ok"))
            + " |"
        )
    met = sum(c["ok"] for c in summary)
    return f"{header}{met} of {len(summary)} cells meet all four targets.\n\n" + "\n".join(lines) + "\n"


def fig_grid(summary: list[dict], speeds, heights, path: Path, title: str) -> None:
    """Three heat maps over (v_x,cmd, z_tgt): mean power, abs(v_x mean - cmd), apex error.

    Each cell shows its value; a cell that misses the panel's target (v_x or apex) or has falls is hatched
    and its value written in red (with its fall count). Undefined values (no apex) are grey, '-'.
    """
    plt = _plt()
    speeds, heights = [float(v) for v in speeds], [float(z) for z in heights]
    by_cell = {(c["vx_cmd"], c["z_tgt"]): c for c in summary}
    panels = (
        ("mean_power_w", None, "mean power [W]", "viridis", 2),
        ("vx_abs_error", "vx_ok", "|v_x mean - v_x,cmd| [m/s]", "Blues", 3),
        ("apex_height_error", "apex_ok", "apex error [m]", "Purples", 3),
    )
    fig, axes = plt.subplots(1, 3, figsize=(4.2 * 3, 0.9 * len(heights) + 2.0), layout="constrained")
    for ax, (key, ok_key, label, cmap_name, digits) in zip(axes, panels, strict=True):
        data = np.array([[by_cell[(v, z)][key] for v in speeds] for z in heights], dtype=np.float64)  # None -> nan
        cmap = plt.get_cmap(cmap_name).with_extremes(bad="0.85")
        finite = data[np.isfinite(data)]
        vmin, vmax = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
        vmin = 0.0 if ok_key is not None else vmin  # an error's scale starts at no error
        if vmax - vmin < 1e-12:
            vmin, vmax = vmin - 0.5, vmax + 0.5
        im = ax.imshow(np.ma.masked_invalid(data), origin="lower", cmap=cmap, vmin=vmin, vmax=vmax, aspect="auto")
        fig.colorbar(im, ax=ax, label=label, shrink=0.9)
        for i, z in enumerate(heights):
            for j, v in enumerate(speeds):
                c = by_cell[(v, z)]
                fails = not c["no_falls"] or (ok_key is not None and not c[ok_key])
                value = data[i, j]
                text = "-" if not np.isfinite(value) else f"{value:.{digits}f}"
                if not c["no_falls"]:
                    text += f"\nfalls {c['falls']}"
                style = {"ha": "center", "va": "center", "fontsize": 8}
                if fails:
                    ax.add_patch(
                        plt.Rectangle((j - 0.5, i - 0.5), 1, 1, fill=False, hatch="//", ec="tab:red", lw=0, alpha=0.6)
                    )
                    style.update(color="tab:red", fontweight="bold", bbox={"fc": "w", "ec": "none", "alpha": 0.85})
                elif np.isfinite(value):
                    r, g, b, _ = cmap(im.norm(value))
                    style.update(color="k" if 0.299 * r + 0.587 * g + 0.114 * b > 0.5 else "w")
                ax.text(j, i, text, **style)
        ax.set_xticks(range(len(speeds)), [f"{v:g}" for v in speeds])
        ax.set_yticks(range(len(heights)), [f"{z:g}" for z in heights])
        ax.set_xlabel("v_x,cmd [m/s]")
        ax.set_ylabel("z_tgt [m]")
        ax.set_title(label, fontsize=9)
    fig.suptitle(title, fontsize=10)
    fig.savefig(path, dpi=120)
    plt.close(fig)


# --------------------------------------------------------------------------------------------------- step


def step_index(dt: float, t_step: float) -> int:
    """The first control step commanded V1: the first one starting at or after ``t_step`` (so it starts at
    ``step_index * dt``, ``t_step`` rounded up to the control period)."""
    return int(np.ceil(t_step / dt - 1e-6))


def step_schedule(num_steps: int, dt: float, num_envs: int, v0: float, v1: float, t_step: float) -> np.ndarray:
    """(num_steps, num_envs) v_x,cmd of each control step: ``v0`` before :func:`step_index`, then ``v1``."""
    per_step = np.where(np.arange(num_steps) < step_index(dt, t_step), v0, v1)
    return np.repeat(per_step[:, None].astype(np.float64), num_envs, axis=1)


def window_mean(t: np.ndarray, v_x: np.ndarray, t_step: float, window_s: float = SETTLE_WINDOW_S) -> np.ndarray:
    """(K + 1,) mean of ``v_x`` over the ``window_s`` window centred on each sample at ``t >= t_step`` (NaN before).

    Only samples from ``t_step`` on count and every window is whole: within half a window of the step or of
    the end the window is shifted inwards (it starts at the step, or ends at the end). All NaN when less than
    one window follows the step.
    """
    t, v = np.asarray(t, np.float64), np.asarray(v_x, np.float64)
    out = np.full(len(t), np.nan)
    after = np.flatnonzero(t >= t_step - 1e-9)
    if len(after) < 2:
        return out
    width = max(int(round(window_s / (t[after[1]] - t[after[0]]))), 1)  # samples per window
    va = v[after]
    if len(va) < width:
        return out
    c = np.concatenate([[0.0], np.cumsum(va)])
    starts = (c[width:] - c[:-width]) / width  # starts[j]: the window of samples j .. j + width - 1
    out[after] = starts[np.clip(np.arange(len(va)) - width // 2, 0, len(starts) - 1)]
    return out


def settle_time(
    t: np.ndarray,
    v_x: np.ndarray,
    v_target: float,
    t_step: float,
    window_s: float = SETTLE_WINDOW_S,
    tol: float = SETTLE_TOL,
) -> float | None:
    """Settle time [s]: from ``t_step`` to the first time from which :func:`window_mean` of ``v_x`` stays
    within ``tol`` of ``v_target`` until the end.

    ``t``, ``v_x``: (K + 1,) samples [s, m/s]. The window (one hop) averages the hop's own speed oscillation
    out. None if the last whole window is outside the band (NaN, a non-finite state, is outside), or if less
    than one window follows the step.
    """
    t = np.asarray(t, np.float64)
    after = t >= t_step - 1e-9
    mean = window_mean(t, v_x, t_step, window_s)[after]
    if not len(mean) or not np.isfinite(mean[-1]):
        return None
    outside = np.flatnonzero(~(np.abs(mean - v_target) <= tol + 1e-12))
    if len(outside) and outside[-1] == len(mean) - 1:
        return None
    first = int(outside[-1]) + 1 if len(outside) else 0
    return round(float(t[after][first] - t_step), 6)


def step_settle_times(t: np.ndarray, v_x: np.ndarray, done: np.ndarray, v1: float, t_step: float) -> list[float | None]:
    """:func:`settle_time` of every env (v_x (K + 1, N), done (K, N)); None for an env that reset after the step."""
    t_end = np.asarray(t)[1:]
    reset_after = np.any(np.asarray(done)[t_end > t_step + 1e-9], axis=0)
    return [None if reset_after[i] else settle_time(t, v_x[:, i], v1, t_step) for i in range(v_x.shape[1])]


def fig_step(
    t: np.ndarray,
    v_x: np.ndarray,
    v_x_cmd: np.ndarray,
    t_step: float,
    settle: list[float | None],
    path: Path,
    title: str,
) -> None:
    """v_x (K + 1, N) of every env (thin), their mean and its window mean, the command (K + 1,), the band
    +- SETTLE_TOL around it and each env's settle time (a triangle at the top at t_step + settle; dashed: their
    mean)."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(8, 4.2))
    for i in range(v_x.shape[1]):
        ax.plot(t, v_x[:, i], color="tab:red", lw=0.5, alpha=0.35, label="v_x, each env" if i == 0 else None)
    mean = np.nanmean(v_x, axis=1)
    ax.plot(t, mean, color="tab:red", lw=1.8, label="v_x, mean over envs")
    ax.plot(t, window_mean(t, mean, t_step), color="tab:red", lw=1.0, ls="--", label="its 0.5 s window mean")
    ax.plot(t, v_x_cmd, color="k", ls="--", lw=1.1, label="v_x,cmd")
    ax.fill_between(
        t, v_x_cmd - SETTLE_TOL, v_x_cmd + SETTLE_TOL, color="k", alpha=0.1, lw=0, label=f"± {SETTLE_TOL:g} m/s"
    )
    ax.axvline(t_step, color="0.4", ls=":", lw=1)
    times = [t_step + s for s in settle if s is not None]
    if times:
        ax.plot(times, np.full(len(times), 0.97), "v", color="tab:blue", ms=6, transform=ax.get_xaxis_transform(),
                label=f"settled ({len(times)} of {len(settle)} envs)")  # fmt: skip
        ax.axvline(
            float(np.mean(times)), color="tab:blue", ls="--", lw=1, label=f"mean settle {np.mean(times) - t_step:.2f} s"
        )
    ax.set_xlabel("time [s]")
    ax.set_ylabel("v_x [m/s]")
    ax.set_xlim(t[0], t[-1])
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    ax.set_title(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
