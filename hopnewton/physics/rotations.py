"""Rotation helpers on host arrays, one of each: quaternions are x, y, z, w (Warp/Newton order), body-to-world.

The NumPy helpers work in float64. :func:`quat_to_matrix_torch` is :func:`quat_to_matrix`'s formula on torch tensors
(the hover baseline's, on the policy's device and in its dtype); it imports torch when called, so the kernel modules
that import this one stay torch-free. Warp kernels cannot call these; they use Warp's built-ins instead
(``wp.quat_rotate``, ``wp.quat_rotate_inv``, and ``wp.quat_to_rpy``, whose roll, pitch, yaw are :func:`euler_zyx`'s
formulas), so the Warp side keeps no copy of its own."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    import torch


def euler_zyx(quat_xyzw: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Roll, pitch, yaw [rad] of the intrinsic Z-Y-X sequence (the paper's theta_x, theta_y, theta_z)."""
    x, y, z, w = np.moveaxis(np.asarray(quat_xyzw, np.float64), -1, 0)
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def quat_rotate(q_xyzw: np.ndarray, v: np.ndarray) -> np.ndarray:
    """The vector v (3,) rotated by the unit quaternion q_xyzw (4,): v + 2 u x (u x v + w v), u = (x, y, z)."""
    x, y, z, w = q_xyzw
    u = np.array([x, y, z])
    return v + 2.0 * np.cross(u, np.cross(u, v) + w * v)


def _matrix_entries(x, y, z, w) -> list:
    """The nine entries of the rotation matrix of the unit quaternion (x, y, z, w), row by row; x, y, z, w are
    NumPy arrays or torch tensors of one shape."""
    return [
        1 - 2 * (y * y + z * z),
        2 * (x * y - z * w),
        2 * (x * z + y * w),
        2 * (x * y + z * w),
        1 - 2 * (x * x + z * z),
        2 * (y * z - x * w),
        2 * (x * z - y * w),
        2 * (y * z + x * w),
        1 - 2 * (x * x + y * y),
    ]


def quat_to_matrix(quat_xyzw: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) of unit quaternions (..., 4), float64; R[2, 2] = cos of the tilt."""
    q = np.asarray(quat_xyzw, dtype=np.float64)
    return np.stack(_matrix_entries(*np.moveaxis(q, -1, 0)), -1).reshape(*q.shape[:-1], 3, 3)


def quat_to_matrix_torch(quat_xyzw: torch.Tensor) -> torch.Tensor:
    """:func:`quat_to_matrix` on a tensor (..., 4): (..., 3, 3) in its dtype, on its device."""
    import torch

    return torch.stack(_matrix_entries(*quat_xyzw.unbind(-1)), dim=-1).reshape(*quat_xyzw.shape[:-1], 3, 3)
