"""The stride window of the stride-averaged tracking term ``vel_stride`` (``RewardConfig.w_vel_stride``).

A stride runs from one touchdown to the next, or ``RewardConfig.stride_max_s`` without one. When it ends, the term
pays n exp(-e_bar^2 / sigma_v^2) for its n control steps and their mean speed error e_bar = mean(v_x - v_x_cmd): a
per-step kernel of the stride's mean speed, paid in one piece right after the actions that made the stride (as
legged_gym pays its air-time reward at touchdown). The reward kernel (``hopnewton/env/rewards.py``) weighs it.
"""

from __future__ import annotations

import numpy as np
import warp as wp


@wp.kernel
def stride_track_kernel(
    lin_vel_w: wp.array[wp.vec3],
    v_x_cmd: wp.array[wp.float32],
    touchdown: wp.array[wp.int32],
    done: wp.array[wp.bool],
    terminated: wp.array[wp.int32],
    max_steps: wp.float32,
    sigma_v: wp.float32,
    window: wp.array[wp.vec2],
    vel_stride_out: wp.array[wp.float32],
):
    """The ``vel_stride`` term of this step, before its weight; one thread per env.

    ``window[env]`` = (sum of v_x - v_x_cmd, steps) of the open stride. This step joins it; a touchdown, or
    ``max_steps`` steps without one, closes it and pays n exp(-(sum / n)^2 / sigma_v^2). An env that is done this
    step starts its next episode with an empty window; one that failed (``terminated``) is not paid for a stride it
    closed in the fall, one that timed out is (the stride was run within the episode).
    """
    env = wp.tid()
    w = window[env]
    err_sum = w[0] + (lin_vel_w[env][0] - v_x_cmd[env])
    n = w[1] + 1.0
    out = wp.float32(0.0)
    if touchdown[env] == 1 or n >= max_steps:
        mean = err_sum / n
        out = n * wp.exp(-mean * mean / (sigma_v * sigma_v))
        err_sum = 0.0
        n = 0.0
    if terminated[env] != 0:
        out = 0.0
    if done[env]:
        err_sum = 0.0
        n = 0.0
    window[env] = wp.vec2(err_sum, n)
    vel_stride_out[env] = out


def stride_track_np(
    v_x: np.ndarray,
    v_x_cmd: np.ndarray,
    touchdown: np.ndarray,
    done: np.ndarray,
    terminated: np.ndarray,
    max_steps: float,
    sigma_v: float,
    window: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Float64 reference of ``stride_track_kernel`` for one step: (the term (N,), the next window (N, 2))."""
    err_sum = window[:, 0] + (np.asarray(v_x, np.float64) - np.asarray(v_x_cmd, np.float64))
    n = window[:, 1] + 1.0
    close = (np.asarray(touchdown) == 1) | (n >= max_steps)
    out = np.where(close, n * np.exp(-((err_sum / n) ** 2) / sigma_v**2), 0.0)
    keep = ~close & ~np.asarray(done, bool)
    out = np.where(np.asarray(terminated) != 0, 0.0, out)
    return out, np.stack([np.where(keep, err_sum, 0.0), np.where(keep, n, 0.0)], axis=1)
