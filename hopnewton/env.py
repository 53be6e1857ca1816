"""The batched hopping env: an rsl-rl ``VecEnv`` over :class:`hopnewton.sim.HopperSim`.

One ``step(actions)``: actions (N, 4) -> throttle -> motor model and 10 physics substeps ->
rewards -> terminations -> resets of finished envs -> observations, all as Warp kernels on the
env's device, captured once as a graph (CUDA and CPU) and replayed. Torch sees the Warp arrays
through zero-copy views; what ``step`` returns are copies (rsl-rl keeps references).

Action mapping (also baked into the exported policy): ``throttle = clip((a + 1) / 2, 0, 1)``,
so a = 0 is throttle 0.5, close to hover (0.553). Non-finite actions become throttle 0. Each step logs the
fraction of this step's action entries (N x 4) that were clipped (finite, outside [-1, 1]) and that were
non-finite: ``extras["log"]["Health/clipped_actions"]`` and ``["Health/nonfinite_actions"]``.
"""

from __future__ import annotations

import math

import numpy as np
import torch
import warp as wp
from tensordict import TensorDict

from hopnewton import G
from hopnewton.curriculum import CurriculumTracker
from hopnewton.env_config import EnvConfig, RandomizationConfig  # noqa: F401 (re-exported: hopnewton.env.EnvConfig)
from hopnewton.graph import CapturedStep
from hopnewton.motor import motor_params, motor_substep_kernel, sanitize_throttle_kernel
from hopnewton.observations import OBS_DIM, observation_kernel
from hopnewton.rewards import NUM_TERMS, TERM_NAMES, reward_terms_kernel, reward_weights
from hopnewton.sim import HopperSim

METRIC_NAMES: tuple[str, ...] = (
    "power_w",  # mean electrical power of the four motors over the episode [W]
    "vx_error",  # mean |v_x - v_x_cmd| [m/s]
    "apex_error",  # mean |z_apex - z_tgt| over the episode's apexes [m] (evaluation's apex: metrics.find_apexes)
    "contact_fraction",  # fraction of control steps with the foot on the ground
    "fell",  # 1 if the episode ended in a failure termination
)
NUM_METRICS = len(METRIC_NAMES)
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
def motor_gain_kernel(throttle: wp.array2d[float], gain: wp.array2d[float], out: wp.array2d[float]):
    env, i = wp.tid()
    out[env, i] = wp.clamp(throttle[env, i] * gain[env, i], 0.0, 1.0)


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

    The apex is evaluation's (``hopnewton.metrics.find_apexes``): the highest COM height of a flight phase, from a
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


@wp.func
def uniform(state: wp.uint32, lo: float, hi: float) -> float:
    return lo + (hi - lo) * wp.randf(state)


@wp.func
def curriculum_top(vx_range: wp.vec2, vx_max: wp.array[float]) -> float:
    """The top of the sampled command range: the curriculum's bound, kept inside ``vx_range``."""
    return wp.max(vx_range[0], wp.min(vx_range[1], vx_max[0]))


@wp.kernel
def sample_reset_kernel(
    done: wp.array[wp.bool],
    seed: int,
    counter: wp.array[wp.int32],
    vx_range: wp.vec2,
    vx_max: wp.array[float],
    z_range: wp.vec2,
    init_z: wp.vec2,
    init_vz: wp.vec2,
    init_vx_frac: wp.vec2,
    tilt: float,
    yaw: float,
    rate: float,
    gain_range: wp.vec2,
    randomize_gain: int,
    joint_q: wp.array2d[float],
    joint_qd: wp.array2d[float],
    v_x_cmd: wp.array[float],
    z_tgt: wp.array[float],
    gain: wp.array2d[float],
    throttle_prev: wp.array2d[float],
    omega: wp.array2d[float],
    episode_length: wp.array[wp.int32],
    flight: wp.array[wp.vec3],
):
    """Random initial state and commands for the envs that are done."""
    env = wp.tid()
    if not done[env]:
        return
    state = wp.rand_init(seed, env + done.shape[0] * counter[0])
    vx_cmd = uniform(state, vx_range[0], curriculum_top(vx_range, vx_max))
    v_x_cmd[env] = vx_cmd
    z_tgt[env] = uniform(state, z_range[0], z_range[1])
    # Small random attitude: rotation about a random horizontal axis by up to `tilt`.
    axis_angle = uniform(state, 0.0, 2.0 * wp.pi)
    angle = uniform(state, 0.0, tilt)
    q_tilt = wp.quat_from_axis_angle(wp.vec3(wp.cos(axis_angle), wp.sin(axis_angle), 0.0), angle)
    q = wp.quat_from_axis_angle(wp.vec3(0.0, 0.0, 1.0), uniform(state, -yaw, yaw)) * q_tilt
    joint_q[env, 0] = 0.0
    joint_q[env, 1] = 0.0
    joint_q[env, 2] = uniform(state, init_z[0], init_z[1])
    joint_q[env, 3] = q[0]
    joint_q[env, 4] = q[1]
    joint_q[env, 5] = q[2]
    joint_q[env, 6] = q[3]
    joint_q[env, 7] = 0.0
    joint_qd[env, 0] = vx_cmd * uniform(state, init_vx_frac[0], init_vx_frac[1])
    joint_qd[env, 1] = 0.0
    joint_qd[env, 2] = uniform(state, init_vz[0], init_vz[1])
    for k in range(3):
        joint_qd[env, 3 + k] = uniform(state, -rate, rate)
    joint_qd[env, 6] = 0.0
    for i in range(4):
        g = 1.0
        if randomize_gain == 1:
            g = uniform(state, gain_range[0], gain_range[1])
        gain[env, i] = g
        throttle_prev[env, i] = 0.0
        omega[env, i] = 0.0
    episode_length[env] = 0
    flight[env] = wp.vec3(0.0, 0.0, 0.0)


@wp.kernel
def resample_commands_kernel(
    seed: int,
    counter: wp.array[wp.int32],
    episode_length: wp.array[wp.int32],
    every_steps: int,
    vx_range: wp.vec2,
    vx_max: wp.array[float],
    z_range: wp.vec2,
    v_x_cmd: wp.array[float],
    z_tgt: wp.array[float],
):
    env = wp.tid()
    if every_steps > 0 and episode_length[env] > 0 and episode_length[env] % every_steps == 0:
        state = wp.rand_init(seed + 7919, env + episode_length.shape[0] * counter[0])
        v_x_cmd[env] = uniform(state, vx_range[0], curriculum_top(vx_range, vx_max))
        z_tgt[env] = uniform(state, z_range[0], z_range[1])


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


# --------------------------------------------------------------------------------------------------- env


class HopEnv:
    """rsl-rl VecEnv of ``cfg.num_envs`` hoppers. See the module docstring for one step."""

    def __init__(self, cfg: EnvConfig):
        cfg.validate()  # again: fields may have been assigned since construction
        self.cfg = cfg
        self.device = cfg.device
        self.num_envs = cfg.num_envs
        self.num_actions = 4
        self.sim = HopperSim(cfg.num_envs, cfg.device, cfg.sim, cfg.motor.yaw_torque_per_thrust)
        dev = self.sim.device
        self.wp_device = dev
        self._torch_stream = None
        if dev.is_cuda:
            # Warp keeps its own stream (graphs cannot be captured on torch's legacy default stream); the two
            # are ordered by stream waits around every replay, with no host sync.
            self._torch_stream = wp.stream_from_torch(torch.cuda.current_stream(torch.device(str(dev))))
            self._warp_stream = wp.get_stream(dev)
        self.control_dt = cfg.sim.control_dt_s
        self.max_episode_length = int(round(cfg.episode_length_s / self.control_dt))
        n = self.num_envs
        self._motor = motor_params(cfg.motor)
        self._alpha = 1.0 - math.exp(-cfg.sim.physics_dt_s / cfg.motor.tau_s)
        asset = self.sim.asset
        self._weights = reward_weights(cfg.reward, cfg.motor.f_max_n, G, asset.leg_stiffness_n_m, asset.total_mass_kg)

        def zeros(shape, dtype=float):
            return wp.zeros(shape, dtype=dtype, device=dev)

        self.actions = zeros((n, 4))
        self.raw_throttle = zeros((n, 4))
        self.throttle = zeros((n, 4))
        self.throttle_motor = zeros((n, 4))
        self.throttle_prev = zeros((n, 4))
        self.motor_gain = wp.ones((n, 4), dtype=float, device=dev)
        self.omega = zeros((n, 4))
        self.thrust_sum = zeros((n, 4))
        self.p_elec_sum = zeros((n, 4))
        self.p_mech_sum = zeros((n, 4))
        self.thrust_mean = zeros((n, 4))
        self.p_elec_mean = zeros((n, 4))
        self.p_mech_mean = zeros((n, 4))
        self.energy_j = zeros(n)
        self.bad_actions = zeros(n, wp.int32)  # this step's clipped + non-finite action entries, per env
        self.nonfinite_actions = zeros(n, wp.int32)  # this step's non-finite action entries, per env
        self.nonfinite = zeros(n, wp.int32)
        self.v_x_cmd = zeros(n)
        self.z_tgt = zeros(n)
        self.terms = zeros((n, NUM_TERMS))
        self.reward = zeros(n)
        self.terminated = zeros(n, wp.int32)
        self.time_out = zeros(n, wp.int32)
        self.done = zeros(n, wp.bool)
        self.cause = zeros(n, wp.int32)
        self.episode_length = zeros(n, wp.int32)
        self.flight = zeros(n, wp.vec3)  # (in flight, height at liftoff, highest since): the apex of each hop
        self.apex_count = zeros(n, wp.int32)
        self.ep_terms = zeros((n, NUM_TERMS))
        self.ep_metrics = zeros((n, NUM_METRICS))
        self.last_terms = zeros((n, NUM_TERMS))
        self.last_metrics = zeros((n, NUM_METRICS))
        self.reset_q = zeros((n, 8))
        self.reset_qd = zeros((n, 7))
        self.counter = zeros(1, wp.int32)
        self.vx_cmd_max = zeros(1)  # the curriculum's bound on the sampled v_x_cmd (CurriculumTracker sets it)
        resample_steps = int(round(cfg.command_resample_s / self.control_dt)) if cfg.command_resample_s > 0 else 0
        self.curriculum = CurriculumTracker(
            cfg.curriculum, cfg.vx_cmd_range, self.control_dt, resample_steps, wp.to_torch(self.vx_cmd_max)
        )
        self.obs = zeros((n, OBS_DIM))
        self.critic_extra = zeros((n, CRITIC_EXTRA_DIM))
        self.mass_scale = wp.ones(n, dtype=float, device=dev)
        self.dampratio = wp.ones(n, dtype=float, device=dev)

        self._randomize_startup()
        # Start every env from a fresh random state, then spread the episodes so they don't reset in lockstep.
        self.done.fill_(True)
        self._reset_done()
        rng = np.random.default_rng(cfg.seed)
        self.episode_length.assign(rng.integers(0, self.max_episode_length, n).astype(np.int32))
        self.done.zero_()
        self._observe()

        t = wp.to_torch
        self._actions_t = t(self.actions)
        self._obs_t = t(self.obs)
        self._critic_extra_t = t(self.critic_extra)
        self._reward_t = t(self.reward)
        self._done_t = t(self.done)
        self._time_out_t = t(self.time_out)
        self._cause_t = t(self.cause)
        self._episode_length_t = t(self.episode_length)
        self._last_terms_t = t(self.last_terms)
        self._last_metrics_t = t(self.last_metrics)
        self._bad_actions_t = t(self.bad_actions)
        self._nonfinite_actions_t = t(self.nonfinite_actions)
        self._nonfinite_t = t(self.nonfinite)
        self._terminated_t = t(self.terminated)
        self._v_x_cmd_t = t(self.v_x_cmd)
        self._lin_vel_t = t(self.sim.lin_vel_w)
        self._contact_t = t(self.sim.contact)
        self._step_graph = CapturedStep(self._step_device, dev, enabled=cfg.use_graph)
        wp.synchronize_device(dev)

    # ---------------------------------------------------------------------------------- set-up

    def _randomize_startup(self) -> None:
        """Per-env body mass and foot contact damping (the paper's xi = [m, e]), fixed for the env's lifetime."""
        rc = self.cfg.randomization
        if not rc.enabled:
            return
        rng = np.random.default_rng(self.cfg.seed + 1)
        n = self.num_envs
        self.set_physical_parameters(rng.uniform(*rc.mass_scale, n), rng.uniform(*rc.contact_dampratio, n))

    def set_physical_parameters(self, mass_scale: np.ndarray, contact_dampratio: np.ndarray) -> None:
        """Scale each env's body mass and inertia and set its foot-contact damping ratio (host-side, not per step)."""
        import newton

        model = self.sim.model
        n = self.num_envs
        mass_scale = np.broadcast_to(np.asarray(mass_scale, np.float32), (n,))
        contact_dampratio = np.broadcast_to(np.asarray(contact_dampratio, np.float32), (n,))
        if not hasattr(self, "_base_mass"):
            self._base_mass = model.body_mass.numpy().copy()
            self._base_inertia = model.body_inertia.numpy().copy()
            self._base_solref = model.mujoco.solref.numpy().copy()
        body_rows = np.arange(n) * 2  # the body of each world; the foot keeps its mass
        mass = self._base_mass.copy()
        inertia = self._base_inertia.copy()
        mass[body_rows] *= mass_scale
        inertia[body_rows] *= mass_scale[:, None, None]
        model.body_mass.assign(mass)
        model.body_inertia.assign(inertia)
        model.body_inv_mass.assign(np.where(mass > 0, 1.0 / np.maximum(mass, 1e-12), 0.0).astype(np.float32))
        model.body_inv_inertia.assign(np.linalg.inv(inertia).astype(np.float32))
        solref = self._base_solref.copy()
        shape_body = model.shape_body.numpy()
        authored = np.flatnonzero(solref[:, 0] > 0)  # the hopper's colliders (the ground keeps its default)
        solref[authored, 1] = contact_dampratio[shape_body[authored] // 2]
        model.mujoco.solref.assign(solref)
        self.sim.solver.notify_model_changed(
            newton.ModelFlags.BODY_INERTIAL_PROPERTIES | newton.ModelFlags.SHAPE_PROPERTIES
        )
        self.mass_scale.assign(mass_scale.astype(np.float32))
        self.dampratio.assign(contact_dampratio.astype(np.float32))

    # ------------------------------------------------------------------------------- the step

    def _launch(self, kernel, dim, inputs, outputs=()):
        wp.launch(kernel, dim=dim, inputs=inputs, outputs=list(outputs), device=self.wp_device)

    def _motor_substep(self, _k: int) -> None:
        self._launch(
            motor_substep_kernel,
            self.num_envs,
            [self.throttle_motor, self.omega, self._motor, self._alpha, self.cfg.sim.physics_dt_s],
            [self.sim.rotor_thrust_n, self.thrust_sum, self.p_elec_sum, self.p_mech_sum, self.energy_j],
        )

    def _reset_done(self) -> None:
        cfg, n = self.cfg, self.num_envs
        rc = cfg.randomization
        self._launch(
            sample_reset_kernel,
            n,
            [
                self.done,
                cfg.seed,
                self.counter,
                wp.vec2(*cfg.vx_cmd_range),
                self.vx_cmd_max,
                wp.vec2(*cfg.z_tgt_range),
                wp.vec2(*cfg.init_z_range),
                wp.vec2(*cfg.init_vz_range),
                wp.vec2(*cfg.init_vx_fraction),
                cfg.init_tilt_rad,
                cfg.init_yaw_rad,
                cfg.init_rate_rad_s,
                wp.vec2(*rc.motor_gain),
                int(rc.enabled),
            ],
            [
                self.reset_q,
                self.reset_qd,
                self.v_x_cmd,
                self.z_tgt,
                self.motor_gain,
                self.throttle_prev,
                self.omega,
                self.episode_length,
                self.flight,
            ],
        )
        self.sim.reset(self.done, self.reset_q, self.reset_qd)
        self._launch(increment_kernel, 1, [self.counter])

    def _observe(self) -> None:
        s = self.sim
        self._launch(
            observation_kernel,
            self.num_envs,
            [s.pos_w, s.quat_w, s.lin_vel_w, s.ang_vel_w, self.throttle_prev, s.contact, self.v_x_cmd, self.z_tgt],
            [self.obs],
        )
        self._launch(
            critic_extra_kernel,
            self.num_envs,
            [s.leg_q, s.leg_qd, s.foot_height, s.lin_vel_w, self.mass_scale, self.dampratio],
            [self.critic_extra],
        )

    def _step_device(self) -> None:
        """Everything of one step after the actions are in ``self.actions``; no host sync (graph-captured)."""
        cfg, n, s = self.cfg, self.num_envs, self.sim
        self._launch(map_actions_kernel, (n, 4), [self.actions], [self.raw_throttle])
        self.bad_actions.zero_()  # the kernel adds to its count: zeroed, it is this step's
        self._launch(sanitize_throttle_kernel, n, [self.raw_throttle], [self.throttle, self.bad_actions])
        self._launch(nonfinite_actions_kernel, n, [self.raw_throttle], [self.nonfinite_actions])
        self._launch(motor_gain_kernel, (n, 4), [self.throttle, self.motor_gain], [self.throttle_motor])
        self.thrust_sum.zero_()
        self.p_elec_sum.zero_()
        self.p_mech_sum.zero_()
        s.step(self._motor_substep)
        self._launch(
            step_means_kernel,
            (n, 4),
            [1.0 / cfg.sim.substeps, self.thrust_sum, self.p_elec_sum, self.p_mech_sum],
            [self.thrust_mean, self.p_elec_mean, self.p_mech_mean],
        )
        self._launch(
            termination_kernel,
            n,
            [
                s.pos_w,
                s.quat_w,
                s.lin_vel_w,
                s.ang_vel_w,
                self.max_episode_length,
                math.cos(cfg.max_tilt_rad),
                cfg.min_body_height_m,
                cfg.max_height_m,
                cfg.max_lateral_m,
            ],
            [self.episode_length, self.terminated, self.time_out, self.done, self.nonfinite, self.cause],
        )
        self._launch(
            reward_terms_kernel,
            n,
            [
                s.pos_w,
                s.quat_w,
                s.lin_vel_w,
                s.ang_vel_w,
                self.thrust_mean,
                self.p_elec_mean,
                self.p_mech_mean,
                self.throttle,
                self.throttle_prev,
                self.v_x_cmd,
                self.z_tgt,
                self.terminated,
                s.contact,
                s.leg_q,
                self._weights,
            ],
            [self.terms, self.reward],
        )
        self._launch(
            nonfinite_reward_kernel,
            n,
            [self.cause, TERM_NAMES.index("termination"), cfg.reward.w_termination],
            [self.terms, self.reward],
        )
        self._launch(
            episode_accumulate_kernel,
            n,
            [
                self.terms,
                self.p_elec_mean,
                s.pos_w,
                s.lin_vel_w,
                s.contact,
                s.touchdown,
                s.liftoff,
                self.v_x_cmd,
                self.z_tgt,
                self.terminated,
                self.cause,
                self.done,
                self.episode_length,
                self.flight,
                self.apex_count,
            ],
            [self.ep_terms, self.ep_metrics, self.last_terms, self.last_metrics],
        )
        wp.copy(self.throttle_prev, self.throttle)
        self._reset_done()
        if cfg.command_resample_s > 0:
            self._launch(
                resample_commands_kernel,
                n,
                [
                    cfg.seed,
                    self.counter,
                    self.episode_length,
                    int(round(cfg.command_resample_s / self.control_dt)),
                    wp.vec2(*cfg.vx_cmd_range),
                    self.vx_cmd_max,
                    wp.vec2(*cfg.z_tgt_range),
                ],
                [self.v_x_cmd, self.z_tgt],
            )
        self._observe()

    # ----------------------------------------------------------------------------- VecEnv API

    @property
    def episode_length_buf(self) -> torch.Tensor:
        return self._episode_length_t

    @episode_length_buf.setter
    def episode_length_buf(self, value: torch.Tensor) -> None:
        self._episode_length_t.copy_(value.to(self._episode_length_t.dtype))

    def get_observations(self) -> TensorDict:
        policy = self._obs_t.clone()
        critic = torch.cat([policy, self._critic_extra_t], dim=1)
        return TensorDict({"policy": policy, "critic": critic}, batch_size=[self.num_envs], device=policy.device)

    def step(self, actions: torch.Tensor):
        """Advance all envs by one control step. Returns (obs, rewards, dones, extras), all copies."""
        self._actions_t.copy_(actions.reshape(self.num_envs, self.num_actions))
        if self._torch_stream is not None:
            self._warp_stream.wait_stream(self._torch_stream)
        self._step_graph()
        if self._torch_stream is not None:
            self._torch_stream.wait_stream(self._warp_stream)
        self.curriculum.update(
            self._lin_vel_t[:, 0],
            self._v_x_cmd_t,
            self._contact_t,
            self._terminated_t,
            self._done_t,
            self._episode_length_t,
        )
        obs = self.get_observations()
        rewards = self._reward_t.clone()
        dones = self._done_t.clone().to(torch.long)
        extras = {"time_outs": self._time_out_t.clone().to(torch.bool), "log": self._episode_log(dones.bool())}
        return obs, rewards, dones, extras

    def _episode_log(self, done: torch.Tensor) -> dict[str, torch.Tensor]:
        """Per-finished-episode values (rsl-rl concatenates them over an iteration and averages)."""
        terms = self._last_terms_t[done]
        metrics = self._last_metrics_t[done]
        # the unweighted episode sum of each term (not Isaac Lab's Episode_Reward, a weighted rate per second)
        log = {f"Episode_Term/{name}": terms[:, k] for k, name in enumerate(TERM_NAMES)}
        log.update({f"Metrics/{name}": metrics[:, k] for k, name in enumerate(METRIC_NAMES)})
        cause = self._cause_t[done]
        for k, name in enumerate(TERMINATION_CAUSES[1:], start=1):
            log[f"Termination/{name}"] = (cause == k).float()
        entries = float(self.num_envs * self.num_actions)
        nonfinite = self._nonfinite_actions_t.sum()
        log["Health/clipped_actions"] = (self._bad_actions_t.sum() - nonfinite).float() / entries
        log["Health/nonfinite_actions"] = nonfinite.float() / entries
        log["Health/nonfinite_resets"] = self._nonfinite_t.sum().float()
        log["Curriculum/vx_cmd_max"] = self.curriculum.bound[0].clone()
        for name, value in self.curriculum.judged.items():  # what its last decision saw
            log[f"Curriculum/top_band_{name}"] = torch.tensor(value)
        return log

    def close(self) -> None:
        pass
