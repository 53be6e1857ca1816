"""One evaluation rollout: the env set up for evaluation (commands pinned, randomization as asked), the policy
stepped in it, and the :class:`Trajectory` it records."""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from hopnewton.eval.settings import EvalError
from hopnewton.rl.run_config import run_env_config
from hopnewton.util.cli import first_line

if TYPE_CHECKING:
    from hopnewton.eval.policies import Policy, PolicySource
    from hopnewton.eval.settings import EvalArgs


def restitution_to_dampratio(e: float) -> float:
    """Contact damping ratio zeta of a linear spring-damper impact whose restitution is ``e``.

    A linear contact of damping ratio zeta < 1 rebounds with e = exp(-zeta pi / sqrt(1 - zeta^2)); the
    inverse is zeta = -ln e / sqrt(pi^2 + ln^2 e), so e = 0 -> zeta = 1 (plastic, the asset's default)
    and e -> 1 -> zeta -> 0. MuJoCo's soft contact is this spring-damper (solref = (timeconst,
    dampratio)), but it is unilateral and the foot is coupled to the body through the leg spring, so
    ``e`` is the nominal restitution of the contact, not a measured bounce of the whole robot.
    """
    if not 0.0 <= e < 1.0:
        raise ValueError(f"restitution must be in [0, 1), got {e}")
    if e == 0.0:
        return 1.0
    ln_e = math.log(e)
    return -ln_e / math.sqrt(math.pi**2 + ln_e**2)


def dampratio_to_restitution(zeta: float) -> float:
    """Inverse of :func:`restitution_to_dampratio` (0 for zeta >= 1)."""
    if zeta >= 1.0:
        return 0.0
    return math.exp(-zeta * math.pi / math.sqrt(1.0 - zeta**2))


def build_env_config(
    source: PolicySource,
    args: EvalArgs,
    num_envs: int,
    vx_range: tuple[float, float],
    z: float | tuple[float, float],
):
    """The task's EnvConfig (with the training run's physics from config.json) set up for evaluation.

    ``vx_range`` and ``z`` (one height, or a (low, high) range) must hold every env's command: the env
    samples its commands from them at a reset before :func:`rollout` pins them again.
    """
    z_range = (float(z), float(z)) if np.isscalar(z) else (float(z[0]), float(z[1]))
    run_env = (source.run_config or {}).get("env")
    try:
        env_cfg = run_env_config(source.task, run_env)
    except (TypeError, ValueError) as exc:
        raise EvalError(f"config.json of {source.path} does not fit task {source.task}: {first_line(exc)}") from None
    dt = env_cfg.sim.control_dt_s
    try:
        env_cfg = replace(
            env_cfg,
            num_envs=num_envs,
            device=args.device,
            seed=args.seed,
            vx_cmd_range=tuple(vx_range),
            z_tgt_range=z_range,
            command_resample_s=0.0,
            episode_length_s=args.duration_s + 100 * dt,  # no timeouts inside the rollout
            init_vx_fraction=(0.0, 0.0),  # start without forward speed: the tracking transient is part of the test
            randomization=replace(env_cfg.randomization, enabled=args.randomize),
            curriculum=replace(env_cfg.curriculum, enabled=False),  # the rollout pins every command itself
        )
    except ValueError as exc:
        raise EvalError(str(exc)) from None
    return env_cfg


def make_env(env_cfg, args: EvalArgs):
    import torch

    from hopnewton.env.env import HopEnv

    try:
        env = HopEnv(env_cfg)
    except ValueError as exc:
        raise EvalError(first_line(exc)) from None
    env.episode_length_buf = torch.zeros(env.num_envs, dtype=torch.int32)  # every env starts its episode now
    mass = env.mass_scale.numpy().copy()
    damp = env.dampratio.numpy().copy()
    if args.mass_scale is not None:
        mass[:] = args.mass_scale
    if args.restitution is not None:
        damp[:] = restitution_to_dampratio(args.restitution)
    if args.contact_dampratio is not None:
        damp[:] = args.contact_dampratio
    if args.mass_scale is not None or args.restitution is not None or args.contact_dampratio is not None:
        env.set_physical_parameters(mass, damp)
    return env


@dataclass
class Trajectory:
    """Host copies of one rollout, at the control rate.

    State arrays have K + 1 rows, at t = k dt (row 0 = the initial state): pos_w, lin_vel_w, ang_vel_w,
    ang_vel_b (K+1, N, 3), quat_w (K+1, N, 4, x y z w), leg_q, foot_height (K+1, N) [m], contact (K+1, N),
    v_x_cmd, z_tgt (K+1, N), body_q (K+1, N, 2, 7: body, foot) if recorded. A row right after a failure
    termination is already the reset state. Step arrays have K rows, step k from t_k to t_{k+1}:
    throttle, thrust_n, p_elec_w, p_mech_w (control-step means), omega_rad_s (at the step's end)
    (K, N, 4); touchdown, liftoff, done, terminated (K, N).
    """

    dt: float
    pos_w: np.ndarray
    quat_w: np.ndarray
    lin_vel_w: np.ndarray
    ang_vel_w: np.ndarray
    ang_vel_b: np.ndarray
    leg_q: np.ndarray
    foot_height: np.ndarray
    contact: np.ndarray
    v_x_cmd: np.ndarray
    z_tgt: np.ndarray
    throttle: np.ndarray
    thrust_n: np.ndarray
    p_elec_w: np.ndarray
    p_mech_w: np.ndarray
    omega_rad_s: np.ndarray
    touchdown: np.ndarray
    liftoff: np.ndarray
    done: np.ndarray
    terminated: np.ndarray
    mass_kg: np.ndarray  # (N,) total mass of each env's robot
    mass_scale: np.ndarray
    contact_dampratio: np.ndarray
    body_q: np.ndarray | None = None

    @property
    def num_steps(self) -> int:
        return self.throttle.shape[0]

    @property
    def num_envs(self) -> int:
        return self.throttle.shape[1]

    @property
    def t(self) -> np.ndarray:
        """(K + 1,) state times [s]."""
        return np.arange(self.num_steps + 1) * self.dt

    def frame_steps(self, fps: float) -> np.ndarray:
        """Index of the recorded state shown in each frame of a video or USD stage at ``fps``: the one nearest to
        t_f = f / fps, f = 0 .. floor(duration fps)."""
        n_frames = int(math.floor(self.num_steps * self.dt * fps + 1e-9)) + 1
        return np.clip(np.rint(np.arange(n_frames) / fps / self.dt).astype(int), 0, self.num_steps)

    def save(self, path: Path) -> None:
        arrays = {f.name: getattr(self, f.name) for f in fields(self) if getattr(self, f.name) is not None}
        arrays["dt"] = np.asarray(self.dt)
        np.savez_compressed(path, **arrays)

    @classmethod
    def load(cls, path: Path) -> Trajectory:
        with np.load(path) as data:
            kwargs = {k: data[k] for k in data.files}
        kwargs["dt"] = float(kwargs["dt"])
        return cls(**kwargs)


class ProgressBar:
    """``[#####.....]  45%  450/1000 steps  3.1 s, ETA 3.8 s`` on stderr, redrawn at most 5 times a second."""

    def __init__(self, total: int, label: str = "", enabled: bool = True, width: int = 30):
        self.total, self.label, self.enabled, self.width = total, label, enabled, width
        self.t0 = time.time()
        self._last = 0.0

    def update(self, done: int) -> None:
        if not self.enabled:
            return
        now = time.time()
        if done < self.total and now - self._last < 0.2:
            return
        self._last = now
        frac = done / max(self.total, 1)
        elapsed = now - self.t0
        eta = elapsed / frac * (1 - frac) if frac > 0 else float("nan")
        bar = "#" * int(round(frac * self.width))
        sys.stderr.write(
            f"\r{self.label}[{bar:<{self.width}}] {100 * frac:3.0f}% {done}/{self.total} steps "
            f"{elapsed:.1f} s, ETA {eta:.1f} s "
        )
        if done >= self.total:
            sys.stderr.write("\n")
        sys.stderr.flush()


class PinnedCommands:
    """Per-env commands (v_x_cmd, z_tgt) held fixed against the env's own sampling: written into the env's command
    arrays by :meth:`pin` (call it after a reset or a change of ``vx`` / ``z``; the env resamples at a reset) and
    into the command columns of the observation the policy sees (:meth:`policy_obs`)."""

    def __init__(self, env, v_x_cmd, z_tgt):
        import torch

        from hopnewton.env.observations import OBS_LAYOUT

        self.env = env
        self.cols = {f.name: f.columns.start for f in OBS_LAYOUT}
        n = env.num_envs
        self.vx = np.broadcast_to(np.asarray(v_x_cmd, np.float32), (n,)).copy()
        self.z = np.broadcast_to(np.asarray(z_tgt, np.float32), (n,)).copy()
        self._vx_t = torch.zeros(n, device=env.device)
        self._z_t = torch.zeros(n, device=env.device)
        self.pin()

    def pin(self) -> None:
        import torch

        self.env.v_x_cmd.assign(self.vx)
        self.env.z_tgt.assign(self.z)
        self._vx_t.copy_(torch.as_tensor(self.vx, device=self.env.device))
        self._z_t.copy_(torch.as_tensor(self.z, device=self.env.device))

    def policy_obs(self, obs):
        obs = obs["policy"]
        obs[:, self.cols["v_x_cmd"]] = self._vx_t
        obs[:, self.cols["z_tgt"]] = self._z_t
        return obs


def rollout(
    env,
    policy: Policy,
    num_steps: int,
    v_x_cmd: np.ndarray,
    z_tgt: np.ndarray,
    record_body_q: bool = False,
    progress: ProgressBar | None = None,
) -> Trajectory:
    """Run ``num_steps`` control steps with each env's command pinned to ``v_x_cmd[i]``, ``z_tgt[i]``.

    ``v_x_cmd`` is per env (N,) (or a scalar), or a schedule (num_steps, N): row k is the command of step k
    (from t_k), what the policy sees at t_k. ``z_tgt`` is per env (N,). The commands are written into the
    env's command arrays at the start, when the schedule changes and after every reset (the env would
    resample them from its ranges), and into the observation's command columns the policy sees.
    """
    import warp as wp

    n = env.num_envs
    v_x_cmd = np.asarray(v_x_cmd, np.float32)
    if v_x_cmd.ndim == 2:
        if v_x_cmd.shape[0] != num_steps:
            raise ValueError(f"a v_x_cmd schedule needs {num_steps} rows, got {v_x_cmd.shape[0]}")
        schedule = np.broadcast_to(v_x_cmd, (num_steps, n)).copy()
    else:
        schedule = np.broadcast_to(v_x_cmd, (max(num_steps, 1), n)).copy()
    commands = PinnedCommands(env, schedule[0], z_tgt)

    s = env.sim
    state_arrays = {
        "pos_w": s.pos_w,
        "quat_w": s.quat_w,
        "lin_vel_w": s.lin_vel_w,
        "ang_vel_w": s.ang_vel_w,
        "ang_vel_b": s.ang_vel_b,
        "leg_q": s.leg_q,
        "foot_height": s.foot_height,
        "contact": s.contact,
    }
    step_arrays = {
        "throttle": env.throttle,
        "thrust_n": env.thrust_mean,
        "p_elec_w": env.p_elec_mean,
        "p_mech_w": env.p_mech_mean,
        "omega_rad_s": env.omega,
        "touchdown": s.touchdown,
        "liftoff": s.liftoff,
        "terminated": env.terminated,
    }
    states = {k: [] for k in state_arrays}
    steps = {k: [] for k in step_arrays}
    steps["done"] = []
    body_q = []

    def record_state():
        for k, a in state_arrays.items():
            states[k].append(np.array(a.numpy()))
        if record_body_q:
            body_q.append(np.array(s.state.body_q.numpy()).reshape(n, 2, 7))

    obs = commands.policy_obs(env.get_observations())
    record_state()
    for k in range(num_steps):
        throttle = policy.act(obs)
        obs_td, _, dones, _ = env.step(2.0 * throttle - 1.0)
        for name, a in step_arrays.items():
            steps[name].append(np.array(a.numpy()))
        done = dones.bool()
        steps["done"].append(done.cpu().numpy())
        record_state()
        changed = k + 1 < num_steps and not np.array_equal(schedule[k + 1], commands.vx)
        if changed:
            commands.vx[:] = schedule[k + 1]
        any_done = bool(done.any())
        if any_done:
            policy.reset(done)
        if changed or any_done:
            commands.pin()
        obs = commands.policy_obs(obs_td)
        if progress is not None:
            progress.update(k + 1)
    wp.synchronize_device(env.wp_device)

    asset = env.sim.asset
    mass_scale = env.mass_scale.numpy().astype(np.float64)
    return Trajectory(
        dt=float(env.control_dt),
        **{k: np.stack(v) for k, v in states.items()},
        v_x_cmd=np.concatenate([schedule[:num_steps], schedule[-1:]]).astype(np.float64),
        z_tgt=np.tile(commands.z.astype(np.float64), (num_steps + 1, 1)),
        **{k: np.stack(v) for k, v in steps.items()},
        mass_kg=asset.body_mass_kg * mass_scale + asset.foot_mass_kg,
        mass_scale=mass_scale,
        contact_dampratio=env.dampratio.numpy().astype(np.float64),
        body_q=np.stack(body_q) if record_body_q else None,
    )
