"""Domain randomization in one place (as MuJoCo Playground's ``randomize.py``): what the env draws, from which
range of :class:`hopnewton.env.config.EnvConfig` and its ``RandomizationConfig``, when, and from which generator.

- **At start-up**, per env, on the host (NumPy's ``default_rng(seed + 1)``), for the env's lifetime: the body mass
  (and inertia) scale and the foot's contact damping ratio, the paper's uncertain xi = [m, e]
  (:func:`startup_draws`, written into the Newton model by :class:`PhysicalParameters`). Only with
  ``randomization.enabled``.
- **At every reset**, per env, on the device (Warp's RNG from ``seed`` and the reset counter): the commands, the
  start state (height, attitude, velocities, rates) and, with ``randomization.enabled``, the per-rotor motor gains
  (``sample_reset_kernel``, its inputs from :func:`sample_reset_inputs`); the gains act at every step through
  ``motor_gain_kernel``.
- **Mid-episode**, every ``command_resample_s``: the commands again (``resample_commands_kernel``, ``seed + 7919``).

The start-state and command ranges are EnvConfig's fields (``init_*``, ``vx_cmd_range``, ``z_tgt_range``), the
physical ones RandomizationConfig's; ``tests/test_sampling.py`` checks that every draw covers its range and that no
two are correlated. :class:`hopnewton.env.env.HopEnv` launches the kernels.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from hopnewton.env.config import EnvConfig
from hopnewton.physics.asset import BODIES_PER_WORLD
from hopnewton.physics.sim import HopperSim

# ------------------------------------------------------------------------------------- at start-up (host)


def startup_draws(cfg: EnvConfig) -> tuple[np.ndarray, np.ndarray] | None:
    """(body mass scale, contact damping ratio), each (N,), drawn once per env at start-up, in that order, from
    ``default_rng(cfg.seed + 1)`` over ``cfg.randomization``'s ranges; None with randomization off (the asset's)."""
    rc = cfg.randomization
    if not rc.enabled:
        return None
    rng = np.random.default_rng(cfg.seed + 1)
    n = cfg.num_envs
    mass_scale = rng.uniform(*rc.mass_scale, n)
    contact_dampratio = rng.uniform(*rc.contact_dampratio, n)
    return mass_scale, contact_dampratio


class PhysicalParameters:
    """Writes per-env body mass and foot-contact damping into ``sim``'s Newton model (host-side, not per step),
    always relative to the model as built (its values read at the first :meth:`apply`)."""

    def __init__(self, sim: HopperSim, num_envs: int):
        self.sim = sim
        self.num_envs = num_envs
        self._base: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None

    def apply(self, mass_scale: np.ndarray, contact_dampratio: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Scale each env's body mass and inertia by ``mass_scale`` [-] and set its colliders' contact damping
        ratio [-] (MuJoCo solref[1]); both broadcast to (N,). Returns them as the (N,) float32 arrays written."""
        import newton

        model = self.sim.model
        n = self.num_envs
        mass_scale = np.broadcast_to(np.asarray(mass_scale, np.float32), (n,))
        contact_dampratio = np.broadcast_to(np.asarray(contact_dampratio, np.float32), (n,))
        if self._base is None:
            self._base = (
                model.body_mass.numpy().copy(),
                model.body_inertia.numpy().copy(),
                model.mujoco.solref.numpy().copy(),
            )
        base_mass, base_inertia, base_solref = self._base
        body_rows = np.arange(n) * BODIES_PER_WORLD  # the body of each world; the foot keeps its mass
        mass = base_mass.copy()
        inertia = base_inertia.copy()
        mass[body_rows] *= mass_scale
        inertia[body_rows] *= mass_scale[:, None, None]
        model.body_mass.assign(mass)
        model.body_inertia.assign(inertia)
        model.body_inv_mass.assign(np.where(mass > 0, 1.0 / np.maximum(mass, 1e-12), 0.0).astype(np.float32))
        model.body_inv_inertia.assign(np.linalg.inv(inertia).astype(np.float32))
        solref = base_solref.copy()
        shape_body = model.shape_body.numpy()
        authored = np.flatnonzero(solref[:, 0] > 0)  # the hopper's colliders (the ground keeps its default)
        solref[authored, 1] = contact_dampratio[shape_body[authored] // BODIES_PER_WORLD]
        model.mujoco.solref.assign(solref)
        self.sim.solver.notify_model_changed(
            newton.ModelFlags.BODY_INERTIAL_PROPERTIES | newton.ModelFlags.SHAPE_PROPERTIES
        )
        return mass_scale.astype(np.float32), contact_dampratio.astype(np.float32)


# ------------------------------------------------------------------- at resets and mid-episode (device)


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
    """Random initial state and commands for the envs that are done.

    One stream per env and reset, ``wp.rand_init(seed, env + N * counter)``, drawn in this order: v_x_cmd, z_tgt,
    the tilt axis and angle, the yaw, z, the forward-speed fraction, v_z, the three body rates, then (with
    ``randomize_gain``) the four motor gains. Reordering them changes every training.
    """
    env = wp.tid()
    if not done[env]:
        return
    state = wp.rand_init(seed, env + done.shape[0] * counter[0])
    vx_cmd = wp.randf(state, vx_range[0], curriculum_top(vx_range, vx_max))
    v_x_cmd[env] = vx_cmd
    z_tgt[env] = wp.randf(state, z_range[0], z_range[1])
    # Small random attitude: rotation about a random horizontal axis by up to `tilt`.
    axis_angle = wp.randf(state, 0.0, 2.0 * wp.pi)
    angle = wp.randf(state, 0.0, tilt)
    q_tilt = wp.quat_from_axis_angle(wp.vec3(wp.cos(axis_angle), wp.sin(axis_angle), 0.0), angle)
    q = wp.quat_from_axis_angle(wp.vec3(0.0, 0.0, 1.0), wp.randf(state, -yaw, yaw)) * q_tilt
    joint_q[env, 0] = 0.0
    joint_q[env, 1] = 0.0
    joint_q[env, 2] = wp.randf(state, init_z[0], init_z[1])
    joint_q[env, 3] = q[0]
    joint_q[env, 4] = q[1]
    joint_q[env, 5] = q[2]
    joint_q[env, 6] = q[3]
    joint_q[env, 7] = 0.0
    joint_qd[env, 0] = vx_cmd * wp.randf(state, init_vx_frac[0], init_vx_frac[1])
    joint_qd[env, 1] = 0.0
    joint_qd[env, 2] = wp.randf(state, init_vz[0], init_vz[1])
    for k in range(3):
        joint_qd[env, 3 + k] = wp.randf(state, -rate, rate)
    joint_qd[env, 6] = 0.0
    for i in range(4):
        g = 1.0
        if randomize_gain == 1:
            g = wp.randf(state, gain_range[0], gain_range[1])
        gain[env, i] = g
        throttle_prev[env, i] = 0.0
        omega[env, i] = 0.0
    episode_length[env] = 0
    flight[env] = wp.vec3(0.0, 0.0, 0.0)


def sample_reset_inputs(cfg: EnvConfig, done, counter, vx_cmd_max) -> list:
    """The inputs of ``sample_reset_kernel`` for ``cfg``: which envs reset (``done``), the reset counter that seeds
    their draws, the curriculum's bound, and the config's ranges."""
    rc = cfg.randomization
    return [
        done,
        cfg.seed,
        counter,
        wp.vec2(*cfg.vx_cmd_range),
        vx_cmd_max,
        wp.vec2(*cfg.z_tgt_range),
        wp.vec2(*cfg.init_z_range),
        wp.vec2(*cfg.init_vz_range),
        wp.vec2(*cfg.init_vx_fraction),
        cfg.init_tilt_rad,
        cfg.init_yaw_rad,
        cfg.init_rate_rad_s,
        wp.vec2(*rc.motor_gain),
        int(rc.enabled),
    ]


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
    """New commands (v_x_cmd, then z_tgt) for every env ``every_steps`` control steps into its episode, from a
    stream of their own (``seed + 7919``), so they do not repeat the reset's draws."""
    env = wp.tid()
    if every_steps > 0 and episode_length[env] > 0 and episode_length[env] % every_steps == 0:
        state = wp.rand_init(seed + 7919, env + episode_length.shape[0] * counter[0])
        v_x_cmd[env] = wp.randf(state, vx_range[0], curriculum_top(vx_range, vx_max))
        z_tgt[env] = wp.randf(state, z_range[0], z_range[1])


@wp.kernel
def motor_gain_kernel(throttle: wp.array2d[float], gain: wp.array2d[float], out: wp.array2d[float]):
    """The throttle each rotor's motor sees: clip(throttle * gain, 0, 1), ``gain`` the env's per-rotor draw
    (``sample_reset_kernel``; 1 with randomization off)."""
    env, i = wp.tid()
    out[env, i] = wp.clamp(throttle[env, i] * gain[env, i], 0.0, 1.0)
