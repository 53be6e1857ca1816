"""The rotation helpers of hopnewton.physics.rotations against each other: the matrix is a rotation, the torch
version is the NumPy one, and the Euler angles and quat_rotate agree with the matrix."""

import numpy as np
import torch

from hopnewton.physics.rotations import euler_zyx, quat_rotate, quat_to_matrix, quat_to_matrix_torch


def random_quats(rng, n):
    q = rng.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def test_quat_to_matrix_is_a_rotation():
    rot = quat_to_matrix(random_quats(np.random.default_rng(3), 32))
    np.testing.assert_allclose(rot @ np.swapaxes(rot, -1, -2), np.broadcast_to(np.eye(3), rot.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(rot), 1.0, rtol=1e-12)


def test_torch_matrix_is_the_numpy_one():
    """Same formula, same operations: equal to the bit in float64, and the float32 tensor's is the float32 NumPy one."""
    q = random_quats(np.random.default_rng(4), 64)
    np.testing.assert_array_equal(quat_to_matrix_torch(torch.from_numpy(q)).numpy(), quat_to_matrix(q))
    rot32 = quat_to_matrix_torch(torch.from_numpy(q.astype(np.float32)))
    assert rot32.dtype == torch.float32 and rot32.shape == (64, 3, 3)
    np.testing.assert_allclose(rot32.numpy(), quat_to_matrix(q.astype(np.float32)), rtol=0, atol=1e-6)
    np.testing.assert_array_equal(quat_to_matrix(q[5]), quat_to_matrix(q)[5])  # one quaternion: (3, 3)


def test_euler_and_rotate_agree_with_the_matrix():
    """R = Rz(yaw) Ry(pitch) Rx(roll), and quat_rotate(q, v) = R v."""
    q = random_quats(np.random.default_rng(5), 32)
    roll, pitch, yaw = euler_zyx(q)

    def axis(angle, i, j):
        m = np.broadcast_to(np.eye(3), (len(angle), 3, 3)).copy()
        c, s = np.cos(angle), np.sin(angle)
        m[:, i, i], m[:, j, j], m[:, i, j], m[:, j, i] = c, c, -s, s
        return m

    np.testing.assert_allclose(axis(yaw, 0, 1) @ axis(pitch, 2, 0) @ axis(roll, 1, 2), quat_to_matrix(q), atol=1e-12)
    v = np.random.default_rng(6).normal(size=3)
    rotated = np.stack([quat_rotate(qi, v) for qi in q])
    np.testing.assert_allclose(rotated, quat_to_matrix(q) @ v, atol=1e-12)
