"""The env's device-side pieces: the termination-cause names and the Warp kernels of one step (action mapping,
terminations, rewards' non-finite guard, episode statistics, the reset counter, the critic's extra observations).
The random draws (resets, command resampling, motor gains) are in :mod:`hopnewton.env.randomize`, the episode
metrics' names in :mod:`hopnewton.env.metric_names`. :class:`hopnewton.env.env.HopEnv` launches them."""

from __future__ import annotations

import warp as wp

from hopnewton.env.metric_names import NUM_METRICS  # episode_accumulate_kernel's columns: EPISODE_METRICS' order
from hopnewton.env.rewards import NUM_TERMS

TERMINATION_CAUSES: tuple[str, ...] = ("none", "tilt", "low", "high", "lateral", "nonfinite")
# Indices into TERMINATION_CAUSES, as the termination kernel writes them (0: no failure).
CAUSE_TILT = wp.constant(TERMINATION_CAUSES.index("tilt"))
CAUSE_LOW = wp.constant(TERMINATION_CAUSES.index("low"))
CAUSE_HIGH = wp.constant(TERMINATION_CAUSES.index("high"))
CAUSE_LATERAL = wp.constant(TERMINATION_CAUSES.index("lateral"))
CAUSE_NONFINITE = wp.constant(TERMINATION_CAUSES.index("nonfinite"))
CRITIC_EXTRA_DIM = 8  # leg_q, leg_qd, foot_height, lin_vel_w (3), mass_scale, contact dampratio


# ----------------------------------------------------------------------------------------------- kernels


@wp.kernel
def map_actions_kernel(actions: wp.array2d[float], raw_throttle: wp.array2d[float]):
    """throttle = (a + 1) / 2 before clipping (clipping and NaN handling: sanitize_throttle_kernel)."""
    env, i = wp.tid()
    raw_throttle[env, i] = 0.5 * (actions[env, i] + 1.0)


@wp.kernel
def nonfinite_actions_kernel(raw_throttle: wp.array2d[float], count: wp.array[wp.int32]):
    """count[env] = this step's non-finite entries of the env's (N, 4) mapped actions (sanitize_throttle_kernel
    makes them throttle 0 and counts them together with the clipped ones)."""
    env = wp.tid()
    n = wp.int32(0)
    for i in range(4):
        if not wp.isfinite(raw_throttle[env, i]):
            n += 1
    count[env] = n


@wp.kernel
def step_means_kernel(
    inv_substeps: float,
    thrust_sum: wp.array2d[float],
    p_elec_sum: wp.array2d[float],
    p_mech_sum: wp.array2d[float],
    thrust_mean: wp.array2d[float],
    p_elec_mean: wp.array2d[float],
    p_mech_mean: wp.array2d[float],
):
    env, i = wp.tid()
    thrust_mean[env, i] = thrust_sum[env, i] * inv_substeps
    p_elec_mean[env, i] = p_elec_sum[env, i] * inv_substeps
    p_mech_mean[env, i] = p_mech_sum[env, i] * inv_substeps


@wp.func
def finite3(v: wp.vec3) -> bool:
    return wp.isfinite(v[0]) and wp.isfinite(v[1]) and wp.isfinite(v[2])


@wp.kernel
def termination_kernel(
    pos_w: wp.array[wp.vec3],
    quat_w: wp.array[wp.quat],
    lin_vel_w: wp.array[wp.vec3],
    ang_vel_w: wp.array[wp.vec3],
    max_episode_length: int,
    cos_max_tilt: float,
    min_height: float,
    max_height: float,
    max_lateral: float,
    episode_length: wp.array[wp.int32],
    terminated: wp.array[wp.int32],
    time_out: wp.array[wp.int32],
    done: wp.array[wp.bool],
    nonfinite: wp.array[wp.int32],
    cause: wp.array[wp.int32],
):
    """Failure terminations, with their cause (TERMINATION_CAUSES index) and timeouts."""
    env = wp.tid()
    episode_length[env] = episode_length[env] + 1
    p = pos_w[env]
    q = quat_w[env]
    bad = 0
    fail = 0
    c = 0
    if not (finite3(p) and finite3(lin_vel_w[env]) and finite3(ang_vel_w[env]) and wp.isfinite(q[3])):
        bad = 1
        c = CAUSE_NONFINITE
    else:
        r_zz = wp.quat_rotate(q, wp.vec3(0.0, 0.0, 1.0))[2]
        if r_zz < cos_max_tilt:
            c = CAUSE_TILT
        elif p[2] < min_height:
            c = CAUSE_LOW
        elif p[2] > max_height:
            c = CAUSE_HIGH
        elif wp.abs(p[1]) > max_lateral:
            c = CAUSE_LATERAL
    if c > 0:
        fail = 1
    cause[env] = c
    t_out = 0
    if fail == 0 and episode_length[env] >= max_episode_length:
        t_out = 1
    terminated[env] = fail
    time_out[env] = t_out
    done[env] = fail == 1 or t_out == 1
    if bad == 1:
        nonfinite[env] = nonfinite[env] + 1


@wp.kernel
def nonfinite_reward_kernel(
    cause: wp.array[wp.int32],
    termination_col: int,
    w_termination: float,
    terms: wp.array2d[float],
    reward: wp.array[float],
):
    """An env whose state went non-finite gets only the termination penalty (its other terms are NaN)."""
    env = wp.tid()
    if cause[env] == CAUSE_NONFINITE:
        for k in range(NUM_TERMS):
            terms[env, k] = 0.0
        terms[env, termination_col] = -1.0
        reward[env] = -w_termination


@wp.kernel
def episode_accumulate_kernel(
    terms: wp.array2d[float],
    p_elec_mean: wp.array2d[float],
    pos_w: wp.array[wp.vec3],
    lin_vel_w: wp.array[wp.vec3],
    contact: wp.array[wp.int32],
    touchdown: wp.array[wp.int32],
    liftoff: wp.array[wp.int32],
    v_x_cmd: wp.array[float],
    z_tgt: wp.array[float],
    terminated: wp.array[wp.int32],
    cause: wp.array[wp.int32],
    done: wp.array[wp.bool],
    episode_length: wp.array[wp.int32],
    flight: wp.array[wp.vec3],
    apex_count: wp.array[wp.int32],
    ep_terms: wp.array2d[float],
    ep_metrics: wp.array2d[float],
    last_terms: wp.array2d[float],
    last_metrics: wp.array2d[float],
):
    """Episode sums of the reward terms and task metrics; on done, publish them and restart.

    The apex is evaluation's (``hopnewton.eval.metrics.find_apexes``): the highest COM height of a flight phase, from a
    liftoff to the next touchdown with no reset between, counted when it lies above both ends (so hovering has
    none). ``flight[env]`` = (in flight 0/1, height at liftoff, highest height since)."""
    env = wp.tid()
    for k in range(NUM_TERMS):
        ep_terms[env, k] = ep_terms[env, k] + terms[env, k]
    p = 0.0
    for i in range(4):
        p += p_elec_mean[env, i]
    v = lin_vel_w[env]
    if cause[env] != CAUSE_NONFINITE:  # a non-finite state contributes no kinematic metrics
        ep_metrics[env, 0] = ep_metrics[env, 0] + p
        ep_metrics[env, 1] = ep_metrics[env, 1] + wp.abs(v[0] - v_x_cmd[env])
        z = pos_w[env][2]
        f = flight[env]
        if f[0] > 0.5:
            zmax = wp.max(f[2], z)
            f = wp.vec3(1.0, f[1], zmax)
            if touchdown[env] == 1:
                if zmax > f[1] and zmax > z:
                    ep_metrics[env, 2] = ep_metrics[env, 2] + wp.abs(zmax - z_tgt[env])
                    apex_count[env] = apex_count[env] + 1
                f = wp.vec3(0.0, 0.0, 0.0)
        if liftoff[env] == 1:
            f = wp.vec3(1.0, z, z)
        flight[env] = f
        ep_metrics[env, 3] = ep_metrics[env, 3] + float(contact[env])
    if done[env]:
        steps = float(wp.max(episode_length[env], 1))
        for k in range(NUM_TERMS):
            last_terms[env, k] = ep_terms[env, k]
            ep_terms[env, k] = 0.0
        last_metrics[env, 0] = ep_metrics[env, 0] / steps
        last_metrics[env, 1] = ep_metrics[env, 1] / steps
        last_metrics[env, 2] = ep_metrics[env, 2] / float(wp.max(apex_count[env], 1))
        if apex_count[env] == 0:
            last_metrics[env, 2] = z_tgt[env]  # never left the ground or never came down: the full target
        last_metrics[env, 3] = ep_metrics[env, 3] / steps
        last_metrics[env, 4] = float(terminated[env])
        for m in range(NUM_METRICS):
            ep_metrics[env, m] = 0.0
        apex_count[env] = 0
        flight[env] = wp.vec3(0.0, 0.0, 0.0)  # a flight cut by a reset has no apex


@wp.kernel
def increment_kernel(counter: wp.array[wp.int32]):
    counter[0] = counter[0] + 1


@wp.kernel
def critic_extra_kernel(
    leg_q: wp.array[float],
    leg_qd: wp.array[float],
    foot_height: wp.array[float],
    lin_vel_w: wp.array[wp.vec3],
    mass_scale: wp.array[float],
    dampratio: wp.array[float],
    out: wp.array2d[float],
):
    env = wp.tid()
    v = lin_vel_w[env]
    out[env, 0] = leg_q[env]
    out[env, 1] = leg_qd[env]
    out[env, 2] = foot_height[env]
    out[env, 3] = v[0]
    out[env, 4] = v[1]
    out[env, 5] = v[2]
    out[env, 6] = mass_scale[env]
    out[env, 7] = dampratio[env]
