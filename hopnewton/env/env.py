"""The batched hopping env: an rsl-rl ``VecEnv`` over :class:`hopnewton.physics.sim.HopperSim`.

One ``step(actions)``: actions (N, 4) -> throttle -> motor model and 10 physics substeps ->
rewards -> terminations -> resets of finished envs -> observations, all as Warp kernels on the
env's device, captured once as a graph (CUDA and CPU) and replayed. Torch sees the Warp arrays
through zero-copy views; what ``step`` returns are copies (rsl-rl keeps references).
What is randomized (start-up physics, reset draws, command resampling) is in :mod:`hopnewton.env.randomize`.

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
from hopnewton.env.config import EnvConfig
from hopnewton.env.curriculum import CurriculumTracker
from hopnewton.env.kernels import (
    CRITIC_EXTRA_DIM,
    TERMINATION_CAUSES,
    critic_extra_kernel,
    episode_accumulate_kernel,
    increment_kernel,
    map_actions_kernel,
    nonfinite_actions_kernel,
    nonfinite_reward_kernel,
    step_means_kernel,
    termination_kernel,
)
from hopnewton.env.metric_names import METRIC_NAMES, NUM_METRICS, log_key
from hopnewton.env.observations import OBS_DIM, observation_kernel
from hopnewton.env.randomize import (
    PhysicalParameters,
    motor_gain_kernel,
    resample_commands_kernel,
    sample_reset_inputs,
    sample_reset_kernel,
    startup_draws,
)
from hopnewton.env.rewards import NUM_TERMS, TERM_NAMES, reward_terms_kernel, reward_weights
from hopnewton.env.stride import stride_track_kernel
from hopnewton.physics.graph import CapturedStep
from hopnewton.physics.motor import motor_params, motor_substep_kernel, sanitize_throttle_kernel
from hopnewton.physics.sim import HopperSim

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
        self._stride_steps = float(max(1, round(cfg.reward.stride_max_s / self.control_dt)))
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
        self.stride_window = zeros(n, wp.vec2)  # the open stride (sum of v_x - v_x_cmd, steps): env/stride.py
        self.vel_stride = zeros(n)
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
        self.waste_scale = wp.ones(1, dtype=float, device=dev)  # the energy curriculum's factor on w_waste (ditto)
        self.vel_err_scale = wp.ones(1, dtype=float, device=dev)  # its 0-or-1 factor on w_vel_err (ditto)
        resample_steps = int(round(cfg.command_resample_s / self.control_dt)) if cfg.command_resample_s > 0 else 0
        self.curriculum = CurriculumTracker(
            cfg.curriculum,
            cfg.vx_cmd_range,
            self.control_dt,
            resample_steps,
            wp.to_torch(self.vx_cmd_max),
            wp.to_torch(self.waste_scale),
            wp.to_torch(self.vel_err_scale),
        )
        self.obs = zeros((n, OBS_DIM))
        self.critic_extra = zeros((n, CRITIC_EXTRA_DIM))
        self.mass_scale = wp.ones(n, dtype=float, device=dev)
        self.dampratio = wp.ones(n, dtype=float, device=dev)

        self._physical = PhysicalParameters(self.sim, n)
        physical = startup_draws(cfg)  # the paper's xi = [m, e] per env, fixed for the env's lifetime
        if physical is not None:
            self.set_physical_parameters(*physical)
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

    def set_physical_parameters(self, mass_scale: np.ndarray, contact_dampratio: np.ndarray) -> None:
        """Scale each env's body mass and inertia and set its foot-contact damping ratio (host-side, not per step;
        :class:`hopnewton.env.randomize.PhysicalParameters`); the critic sees both."""
        mass_scale, contact_dampratio = self._physical.apply(mass_scale, contact_dampratio)
        self.mass_scale.assign(mass_scale)
        self.dampratio.assign(contact_dampratio)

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
        self._launch(
            sample_reset_kernel,
            n,
            sample_reset_inputs(cfg, self.done, self.counter, self.vx_cmd_max),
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
            stride_track_kernel,
            n,
            [
                s.lin_vel_w,
                self.v_x_cmd,
                s.touchdown,
                self.done,
                self.terminated,
                self._stride_steps,
                cfg.reward.sigma_v,
            ],
            [self.stride_window, self.vel_stride],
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
                self.waste_scale,
                self.vel_err_scale,
                self.vel_stride,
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
        log.update({log_key(name): metrics[:, k] for k, name in enumerate(METRIC_NAMES)})
        cause = self._cause_t[done]
        for k, name in enumerate(TERMINATION_CAUSES[1:], start=1):
            log[f"Termination/{name}"] = (cause == k).float()
        entries = float(self.num_envs * self.num_actions)
        nonfinite = self._nonfinite_actions_t.sum()
        log["Health/clipped_actions"] = (self._bad_actions_t.sum() - nonfinite).float() / entries
        log["Health/nonfinite_actions"] = nonfinite.float() / entries
        log["Health/nonfinite_resets"] = self._nonfinite_t.sum().float()
        log["Curriculum/vx_cmd_max"] = self.curriculum.bound[0].clone()
        if self.curriculum.ramps_waste:  # the energy curriculum
            log["Curriculum/waste_scale"] = self.curriculum.waste_scale[0].clone()
        if self.curriculum.gates_vel_err:  # the linear speed-error cost waits for the bound
            log["Curriculum/vel_err_scale"] = self.curriculum.vel_err_scale[0].clone()
        for name, value in self.curriculum.judged.items():  # what its last decision saw
            log[f"Curriculum/top_band_{name}"] = torch.tensor(value)
        return log

    def close(self) -> None:
        pass
