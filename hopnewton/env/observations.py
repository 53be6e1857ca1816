"""The 18-D policy observation o_t = [s_t, g_t] (paper Sec. II-E) as a Warp kernel + a float64 reference.

``OBS_LAYOUT`` is the one description of the layout; the kernel writes the same columns (the tests check it).
Quaternion convention: x, y, z, w (Warp/Newton order, so no reordering anywhere in the codebase), body-to-world,
sign-canonicalized to w >= 0: q and -q are the same rotation, and one sign per rotation keeps the observation a
continuous function of the attitude around upright, where the hopper lives.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import warp as wp

from hopnewton.physics.motor import NUM_ROTORS
from hopnewton.physics.rotations import quat_to_matrix


class ObsField(NamedTuple):
    name: str
    columns: slice
    unit: str
    frame: str


OBS_LAYOUT: tuple[ObsField, ...] = (
    ObsField("z", slice(0, 1), "m", "world: COM height above the ground plane"),
    ObsField("quat_xyzw", slice(1, 5), "-", "body-to-world, x y z w, w >= 0"),
    ObsField("lin_vel_b", slice(5, 8), "m/s", "body: COM velocity"),
    ObsField("ang_vel_b", slice(8, 11), "rad/s", "body"),
    ObsField("throttle_prev", slice(11, 15), "-", "rotors 0..3: the action applied in the last control step"),
    ObsField("contact", slice(15, 16), "-", "1 if the foot touches the ground, else 0"),
    ObsField("v_x_cmd", slice(16, 17), "m/s", "world x (the fixed heading)"),
    ObsField("z_tgt", slice(17, 18), "m", "world: target apex height (specific energy)"),
)
OBS_DIM = 18

# Column offsets for the kernel, taken from OBS_LAYOUT so the layout is written down once.
_START = {f.name: f.columns.start for f in OBS_LAYOUT}
_Z = wp.constant(_START["z"])
_QUAT = wp.constant(_START["quat_xyzw"])
_LIN_VEL_B = wp.constant(_START["lin_vel_b"])
_ANG_VEL_B = wp.constant(_START["ang_vel_b"])
_THROTTLE_PREV = wp.constant(_START["throttle_prev"])
_CONTACT = wp.constant(_START["contact"])
_V_X_CMD = wp.constant(_START["v_x_cmd"])
_Z_TGT = wp.constant(_START["z_tgt"])


@wp.func
def canonical_quat(q: wp.quat) -> wp.quat:
    """q or -q, whichever has w >= 0 (the same rotation)."""
    if q[3] < 0.0:
        return -q
    return q


@wp.kernel
def observation_kernel(
    pos_w: wp.array[wp.vec3],
    quat_w: wp.array[wp.quat],
    lin_vel_w: wp.array[wp.vec3],
    ang_vel_w: wp.array[wp.vec3],
    throttle_prev: wp.array2d[wp.float32],
    contact: wp.array[wp.int32],
    v_x_cmd: wp.array[wp.float32],
    z_tgt: wp.array[wp.float32],
    obs_out: wp.array2d[wp.float32],
):
    """obs_out (N, 18) in OBS_LAYOUT order; one thread per env.

    pos_w, lin_vel_w, ang_vel_w: COM position [m], COM velocity [m/s], angular velocity [rad/s], world frame.
    quat_w: unit body-to-world rotation (x, y, z, w). Body-frame velocities are quat_rotate_inv(q, v_w).
    throttle_prev (N, 4), contact (N,) (nonzero = touching), v_x_cmd, z_tgt (N,).
    """
    env = wp.tid()
    q = quat_w[env]
    q_obs = canonical_quat(q)
    v_b = wp.quat_rotate_inv(q, lin_vel_w[env])
    w_b = wp.quat_rotate_inv(q, ang_vel_w[env])

    obs_out[env, _Z] = pos_w[env][2]
    for k in range(4):
        obs_out[env, _QUAT + k] = q_obs[k]
    for k in range(3):
        obs_out[env, _LIN_VEL_B + k] = v_b[k]
        obs_out[env, _ANG_VEL_B + k] = w_b[k]
    for i in range(NUM_ROTORS):
        obs_out[env, _THROTTLE_PREV + i] = throttle_prev[env, i]
    obs_out[env, _CONTACT] = wp.where(contact[env] != 0, 1.0, 0.0)
    obs_out[env, _V_X_CMD] = v_x_cmd[env]
    obs_out[env, _Z_TGT] = z_tgt[env]


def compute_observations(
    pos_w: wp.array,
    quat_w: wp.array,
    lin_vel_w: wp.array,
    ang_vel_w: wp.array,
    throttle_prev: wp.array,
    contact: wp.array,
    v_x_cmd: wp.array,
    z_tgt: wp.array,
    obs_out: wp.array,
) -> None:
    """Launch ``observation_kernel`` over the N envs of ``pos_w``."""
    wp.launch(
        observation_kernel,
        dim=pos_w.shape[0],
        inputs=[pos_w, quat_w, lin_vel_w, ang_vel_w, throttle_prev, contact, v_x_cmd, z_tgt],
        outputs=[obs_out],
        device=pos_w.device,
    )


# ----------------------------------------------------------------------------------- float64 NumPy reference


def observations_np(
    pos_w: np.ndarray,
    quat_w: np.ndarray,
    lin_vel_w: np.ndarray,
    ang_vel_w: np.ndarray,
    throttle_prev: np.ndarray,
    contact: np.ndarray,
    v_x_cmd: np.ndarray,
    z_tgt: np.ndarray,
) -> np.ndarray:
    """Float64 reference of ``observation_kernel``, filled field by field from ``OBS_LAYOUT``. Returns (N, 18)."""
    quat_w = np.asarray(quat_w, dtype=np.float64)
    rot_t = np.swapaxes(quat_to_matrix(quat_w), -1, -2)  # world -> body
    fields = {
        "z": np.asarray(pos_w, np.float64)[:, 2:3],
        "quat_xyzw": np.where(quat_w[:, 3:4] < 0.0, -quat_w, quat_w),
        "lin_vel_b": np.einsum("nij,nj->ni", rot_t, np.asarray(lin_vel_w, np.float64)),
        "ang_vel_b": np.einsum("nij,nj->ni", rot_t, np.asarray(ang_vel_w, np.float64)),
        "throttle_prev": np.asarray(throttle_prev, np.float64),
        "contact": (np.asarray(contact) != 0).astype(np.float64)[:, None],
        "v_x_cmd": np.asarray(v_x_cmd, np.float64)[:, None],
        "z_tgt": np.asarray(z_tgt, np.float64)[:, None],
    }
    obs = np.empty((len(quat_w), OBS_DIM))
    for f in OBS_LAYOUT:
        obs[:, f.columns] = fields[f.name]
    return obs
