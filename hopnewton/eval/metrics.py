"""The metrics of a recorded :class:`~hopnewton.eval.rollout.Trajectory`: per env (:func:`env_metrics`) and as mean
with a 95 % confidence interval over envs (:func:`summarize`, :func:`compute_metrics`). Their names
(``SCALAR_METRICS``) are in :mod:`hopnewton.env.metric_names`, beside training's episode metrics."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from hopnewton import FLOOR_TABLE, G
from hopnewton.env.metric_names import SCALAR_METRICS
from hopnewton.eval.rollout import Trajectory
from hopnewton.physics.rotations import euler_zyx

EVENT_LISTS: tuple[str, ...] = ("touchdown_times", "liftoff_times", "apex_times", "apex_heights", "fall_times")


def pitch_and_rate(traj: Trajectory) -> tuple[np.ndarray, np.ndarray]:
    """theta_y and d(theta_y)/dt = cos(roll) omega_b,y - sin(roll) omega_b,z, (K+1, N) [rad, rad/s]."""
    roll, pitch, _ = euler_zyx(traj.quat_w)
    w_b = traj.ang_vel_b
    return pitch, np.cos(roll) * w_b[..., 1] - np.sin(roll) * w_b[..., 2]


def stance_steps(traj: Trajectory) -> np.ndarray:
    """(K, N) bool: the foot touched the ground during step k (contact at its end, or a contact event in it)."""
    return (traj.contact[1:] != 0) | (traj.touchdown != 0) | (traj.liftoff != 0)


def find_apexes(traj: Trajectory, env: int) -> tuple[list[float], list[float]]:
    """(times, heights) of the apexes of env ``env``: the highest COM sample of each flight phase.

    A flight phase runs from a liftoff to the next touchdown with no reset in between; its maximum counts
    as an apex when it lies above both ends (a real top of a ballistic arc, so hovering gives none).
    """
    z = traj.pos_w[:, env, 2]
    t = traj.t
    lo = np.flatnonzero(traj.liftoff[:, env]) + 1  # state index at the end of the event's step
    td = np.flatnonzero(traj.touchdown[:, env]) + 1
    resets = np.flatnonzero(traj.done[:, env]) + 1
    times, heights = [], []
    for start in lo:
        nxt = td[td > start]
        if not len(nxt):
            break
        end = nxt[0]
        if np.any((resets > start) & (resets <= end)):
            continue
        k = start + int(np.argmax(z[start : end + 1]))
        if start < k < end and z[k] > z[start] and z[k] > z[end]:
            times.append(float(t[k]))
            heights.append(float(z[k]))
    return times, heights


def _finite_or_none(x: float) -> float | None:
    return float(x) if x is not None and np.isfinite(x) else None


def drift_metrics(traj: Trajectory, env: int, t0: float) -> dict:
    """Lateral drift and heading change of env ``env`` over the steady window (state rows from t0 to the end).

    ``lateral_drift_m`` = abs(y_end - y_0) [m]; ``drift_per_5m`` = lateral_drift_m / abs(x_end - x_0) x 5 (None
    below 0.5 m of travel); ``heading_change_rad`` = max over the window of abs(yaw - yaw_0), yaw unwrapped.
    All None if the env reset in the window (its position and heading jump to the new initial state).
    """
    k0 = int(np.searchsorted(traj.t[1:], t0 + 1e-9, side="right"))  # the first steady step (env_metrics' mask)
    none = {"lateral_drift_m": None, "drift_per_5m": None, "heading_change_rad": None}
    if k0 >= traj.num_steps or np.any(traj.done[k0:, env]):
        return none
    pos = traj.pos_w[k0:, env].astype(np.float64)
    if not np.all(np.isfinite(pos)):
        return none
    _, _, yaw = euler_zyx(traj.quat_w[k0:, env])
    drift = float(abs(pos[-1, 1] - pos[0, 1]))
    dx = float(abs(pos[-1, 0] - pos[0, 0]))
    return {
        "lateral_drift_m": drift,
        "drift_per_5m": drift / dx * 5.0 if dx >= 0.5 else None,
        "heading_change_rad": _finite_or_none(np.max(np.abs(np.unwrap(yaw) - yaw[0]))),
    }


def env_metrics(traj: Trajectory, env: int, transient_fraction: float = 0.3) -> dict:
    """Scalar metrics and event lists of one env (docs/EVALUATION.md defines each)."""
    dt, k_steps = traj.dt, traj.num_steps
    duration = k_steps * dt
    t0 = transient_fraction * duration
    t_end = traj.t[1:]
    steady = t_end > t0 + 1e-9
    window = max(duration - t0, dt)
    p = traj.p_elec_w[:, env].sum(-1).astype(np.float64)
    stance = stance_steps(traj)[:, env]
    vx = traj.lin_vel_w[1:, env, 0].astype(np.float64)
    z = traj.pos_w[1:, env, 2].astype(np.float64)
    vx_cmd = traj.v_x_cmd[1:, env]
    z_tgt = float(traj.z_tgt[0, env])

    def mean(x, mask):
        return float(np.mean(x[mask])) if np.any(mask) else None

    apex_t, apex_h = find_apexes(traj, env)
    apex_t, apex_h = np.asarray(apex_t), np.asarray(apex_h)
    steady_apex = apex_h[apex_t > t0] if len(apex_h) else apex_h
    td_times = t_end[traj.touchdown[:, env] != 0]
    lo_times = t_end[traj.liftoff[:, env] != 0]
    fall_times = t_end[traj.terminated[:, env] != 0]
    distance = float(np.sum(vx[steady]) * dt)
    energy_steady = float(np.sum(p[steady]) * dt)
    cot = energy_steady / (traj.mass_kg[env] * G * distance) if distance > 0.05 else None
    hops = int(np.sum(td_times > t0))
    return {
        "mean_power_w": mean(p, steady),
        "mean_power_flight_w": mean(p, steady & ~stance),
        "mean_power_stance_w": mean(p, steady & stance),
        "stance_fraction": float(np.mean(stance[steady])) if np.any(steady) else None,
        "vx_mean": mean(vx, steady),
        "vx_rms_error": float(np.sqrt(np.mean((vx - vx_cmd)[steady] ** 2))) if np.any(steady) else None,
        "z_mean": mean(z, steady),
        "z_rms_error": float(np.sqrt(np.mean((z[steady] - z_tgt) ** 2))) if np.any(steady) else None,
        "apex_height_mean": float(np.mean(steady_apex)) if len(steady_apex) else None,
        "apex_height_error": float(np.mean(np.abs(steady_apex - z_tgt))) if len(steady_apex) else None,
        "apex_height_offset": float(np.mean(steady_apex - z_tgt)) if len(steady_apex) else None,
        "hop_count": hops,
        "hop_frequency_hz": hops / window,
        "falls": int(len(fall_times)),
        "energy_j": float(np.sum(p) * dt),
        "energy_steady_j": energy_steady,
        "distance_m": distance,
        "cost_of_transport": _finite_or_none(cot),
        **drift_metrics(traj, env, t0),
        "touchdown_times": td_times.round(4).tolist(),
        "liftoff_times": lo_times.round(4).tolist(),
        "apex_times": apex_t.round(4).tolist(),
        "apex_heights": apex_h.round(5).tolist(),
        "fall_times": fall_times.round(4).tolist(),
    }


# Two-sided 95 % Student t quantiles t_{0.975, df}, df = 1..30 (no SciPy dependency); 1.96 beyond.
_T975 = (
    (12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228)
    + (2.201, 2.179, 2.160, 2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086)
    + (2.080, 2.074, 2.069, 2.064, 2.060, 2.056, 2.052, 2.048, 2.045, 2.042)
)


def t975(df: int) -> float:
    return _T975[df - 1] if 1 <= df <= len(_T975) else 1.96


def summarize(values: list) -> dict:
    """{"mean", "ci95": [lo, hi], "std", "n", "per_env"} over the envs whose value is defined."""
    x = np.array([v for v in values if v is not None and np.isfinite(v)], np.float64)
    out = {"mean": None, "ci95": [None, None], "std": None, "n": int(len(x)), "per_env": list(values)}
    if len(x):
        m = float(x.mean())
        sd = float(x.std(ddof=1)) if len(x) > 1 else 0.0
        half = t975(len(x) - 1) * sd / math.sqrt(len(x)) if len(x) > 1 else 0.0
        out.update(mean=m, ci95=[m - half, m + half], std=sd)
    return out


def compute_metrics(traj: Trajectory, transient_fraction: float = 0.3, envs: np.ndarray | None = None) -> dict:
    """Every scalar metric summarized over ``envs`` (default all), plus the per-env event lists."""
    envs = np.arange(traj.num_envs) if envs is None else np.asarray(envs)
    per_env = [env_metrics(traj, int(i), transient_fraction) for i in envs]
    out = {k: summarize([m[k] for m in per_env]) for k in SCALAR_METRICS}
    out.update({k: [m[k] for m in per_env] for k in EVENT_LISTS})
    return out


def fmt_summary(summary: dict, digits: int) -> str:
    if summary["mean"] is None:
        return "-"
    m = summary["mean"]
    half = (summary["ci95"][1] - summary["ci95"][0]) / 2
    return f"{m:.{digits}f} ± {half:.{digits}f}" if summary["n"] > 1 else f"{m:.{digits}f}"


def power_floor(vx_cmd: float | None, z_tgt: float | None, path=FLOOR_TABLE) -> float | None:
    """The optimized hop's mean electrical power [W] at this command, or None if the table has no periodic hop."""
    import json

    if vx_cmd is None or z_tgt is None:
        return None
    try:
        cells = json.loads(Path(path).read_text())["cells"]
    except (OSError, ValueError, KeyError):
        return None
    for c in cells:
        if abs(c["vx_cmd_m_s"] - vx_cmd) < 1e-6 and abs(c["z_m"] - z_tgt) < 1e-6 and c["feasible"]:
            return float(c["floor_w"])
    return None
