"""Observation layout and kernel against the float64 NumPy reference."""

import math

import numpy as np
import pytest
import warp as wp

from hopnewton.env import observations
from hopnewton.env.observations import OBS_DIM, OBS_LAYOUT

DEVICE = "cpu"
# float32 kernel vs float64 reference on identical inputs: a quaternion rotation is ~30 float32 operations on
# O(1) values (~1e-6 relative); velocities are O(10), so the absolute floor is 1e-5.
RTOL32 = 1e-5
ATOL32 = 1e-5
# hand-derived values vs the reference on float32-rounded inputs (sin 45 deg ...)
HAND_TOL = {"rtol": 1e-6, "atol": 1e-6}
COLS = {f.name: f.columns for f in OBS_LAYOUT}


def random_quats(rng, n):
    q = rng.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def random_inputs(rng, n):
    return {
        "pos_w": rng.uniform([-2.0, -2.0, 0.0], [2.0, 2.0, 1.0], size=(n, 3)),
        "quat_w": random_quats(rng, n),
        "lin_vel_w": rng.uniform(-3.0, 3.0, size=(n, 3)),
        "ang_vel_w": rng.uniform(-10.0, 10.0, size=(n, 3)),
        "throttle_prev": rng.uniform(0.0, 1.0, size=(n, 4)),
        "contact": rng.integers(0, 2, size=n).astype(np.int32),
        "v_x_cmd": rng.uniform(0.0, 2.0, size=n),
        "z_tgt": rng.uniform(0.2, 0.6, size=n),
    }


def as_float32(inputs):
    return {k: (v if v.dtype == np.int32 else np.asarray(v, dtype=np.float32)) for k, v in inputs.items()}


def run_both(inputs):
    """(kernel obs, reference obs), after checking they agree."""
    inputs = as_float32(inputs)
    dtypes = {"pos_w": wp.vec3, "quat_w": wp.quat, "lin_vel_w": wp.vec3, "ang_vel_w": wp.vec3, "contact": wp.int32}
    arrays = {k: wp.array(v, dtype=dtypes.get(k, wp.float32), device=DEVICE) for k, v in inputs.items()}
    obs = wp.zeros((len(inputs["z_tgt"]), OBS_DIM), dtype=wp.float32, device=DEVICE)
    observations.compute_observations(**arrays, obs_out=obs)
    ref = observations.observations_np(**inputs)
    np.testing.assert_allclose(obs.numpy(), ref, rtol=RTOL32, atol=ATOL32)
    return obs.numpy(), ref


def test_layout_tiles_the_observation():
    names = [f.name for f in OBS_LAYOUT]
    assert len(set(names)) == len(names)
    assert OBS_LAYOUT[0].columns.start == 0 and OBS_LAYOUT[-1].columns.stop == OBS_DIM == 18
    for prev, nxt in zip(OBS_LAYOUT[:-1], OBS_LAYOUT[1:], strict=True):
        assert prev.columns.stop == nxt.columns.start
    widths = {f.name: f.columns.stop - f.columns.start for f in OBS_LAYOUT}
    assert widths == {
        "z": 1,
        "quat_xyzw": 4,
        "lin_vel_b": 3,
        "ang_vel_b": 3,
        "throttle_prev": 4,
        "contact": 1,
        "v_x_cmd": 1,
        "z_tgt": 1,
    }


@pytest.mark.parametrize("seed", [0, 1])
def test_kernel_matches_reference_on_random_inputs(seed):
    inputs = random_inputs(np.random.default_rng(seed), 64)
    obs, ref = run_both(inputs)
    assert np.all(obs[:, COLS["quat_xyzw"]][:, 3] >= 0.0)
    # rotating to the body frame keeps the speed
    for name, key in (("lin_vel_b", "lin_vel_w"), ("ang_vel_b", "ang_vel_w")):
        np.testing.assert_allclose(
            np.linalg.norm(ref[:, COLS[name]], axis=1), np.linalg.norm(inputs[key], axis=1), rtol=1e-6
        )


def test_quaternion_sign_is_canonical():
    """q and -q are the same rotation and give the same observation, with w >= 0."""
    inputs = random_inputs(np.random.default_rng(2), 16)
    flipped = dict(inputs, quat_w=-inputs["quat_w"])
    obs, _ = run_both(inputs)
    obs_flipped, _ = run_both(flipped)
    np.testing.assert_array_equal(obs[:, COLS["quat_xyzw"]], obs_flipped[:, COLS["quat_xyzw"]])
    np.testing.assert_allclose(obs, obs_flipped, rtol=RTOL32, atol=ATOL32)
    assert np.all(obs[:, COLS["quat_xyzw"]][:, 3] >= 0.0)


def test_body_frame_velocities_and_goal_columns():
    """Identity attitude: body = world. A +90 deg yaw (body x = world y): world +x is body -y."""
    s, c = math.sin(math.pi / 4), math.cos(math.pi / 4)
    inputs = {
        "pos_w": np.array([[0.1, 0.2, 0.35], [0.0, 0.0, 0.12], [0.0, 0.0, 0.5]]),
        "quat_w": np.array([[0.0, 0.0, 0.0, 1.0], [0.0, 0.0, s, c], [0.0, 0.0, -s, -c]]),  # the last is -q of the 2nd
        "lin_vel_w": np.array([[1.0, 2.0, 3.0], [1.0, 0.0, 0.0], [1.0, 0.0, 0.0]]),
        "ang_vel_w": np.array([[0.5, -0.5, 2.0], [0.0, 0.0, 2.0], [0.0, 3.0, 0.0]]),
        "throttle_prev": np.array([[0.0, 1.0, 0.25, 0.5], [1.0, 1.0, 1.0, 1.0], [0.0, 0.0, 0.0, 0.0]]),
        "contact": np.array([0, 1, 7], dtype=np.int32),  # any nonzero flag reads as 1
        "v_x_cmd": np.array([1.5, 0.0, 2.0]),
        "z_tgt": np.array([0.4, 0.3, 0.5]),
    }
    _, ref = run_both(inputs)
    np.testing.assert_allclose(ref[:, COLS["z"]][:, 0], [0.35, 0.12, 0.5], **HAND_TOL)
    np.testing.assert_allclose(ref[:, COLS["quat_xyzw"]], [[0, 0, 0, 1], [0, 0, s, c], [0, 0, s, c]], **HAND_TOL)
    np.testing.assert_allclose(ref[:, COLS["lin_vel_b"]], [[1, 2, 3], [0, -1, 0], [0, -1, 0]], **HAND_TOL)
    np.testing.assert_allclose(ref[:, COLS["ang_vel_b"]], [[0.5, -0.5, 2], [0, 0, 2], [3, 0, 0]], **HAND_TOL)
    np.testing.assert_allclose(ref[:, COLS["throttle_prev"]], inputs["throttle_prev"], **HAND_TOL)
    np.testing.assert_array_equal(ref[:, COLS["contact"]][:, 0], [0.0, 1.0, 1.0])
    np.testing.assert_allclose(ref[:, COLS["v_x_cmd"]][:, 0], [1.5, 0.0, 2.0], **HAND_TOL)
    np.testing.assert_allclose(ref[:, COLS["z_tgt"]][:, 0], [0.4, 0.3, 0.5], **HAND_TOL)
