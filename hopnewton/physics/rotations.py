"""Rotation helpers on host arrays, one of each: quaternions are x, y, z, w (Warp/Newton order), body-to-world."""

from __future__ import annotations

import numpy as np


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
