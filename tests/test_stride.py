"""The stride-averaged tracking term ``vel_stride``: its window kernel against the float64 reference, what it is best
at, and its place in the env's step."""

import numpy as np
import pytest
import torch
import warp as wp

from hopnewton.env.config import EnvConfig
from hopnewton.env.env import HopEnv
from hopnewton.env.rewards import TERM_NAMES, RewardConfig
from hopnewton.env.stride import stride_track_kernel, stride_track_np

DEVICE = "cpu"
COL = TERM_NAMES.index("vel_stride")


def _run(v_x, v_x_cmd, touchdown, done, max_steps, sigma_v, terminated=None):
    """The kernel over K steps of N envs (arrays (K, N); ``terminated`` None: no failures): its terms (K, N) and
    its windows (K, N, 2)."""
    terminated = np.zeros_like(done) if terminated is None else terminated
    n = v_x.shape[1]
    window = wp.zeros(n, dtype=wp.vec2, device=DEVICE)
    out = wp.zeros(n, dtype=wp.float32, device=DEVICE)
    terms, windows = [], []
    for k in range(v_x.shape[0]):
        vel = np.zeros((n, 3), np.float32)
        vel[:, 0] = v_x[k]
        inputs = [
            wp.array(vel, dtype=wp.vec3, device=DEVICE),
            wp.array(v_x_cmd[k].astype(np.float32), device=DEVICE),
            wp.array(touchdown[k].astype(np.int32), device=DEVICE),
            wp.array(done[k].astype(bool), device=DEVICE),
            wp.array(terminated[k].astype(np.int32), device=DEVICE),
            float(max_steps),
            float(sigma_v),
        ]
        wp.launch(stride_track_kernel, dim=n, inputs=inputs, outputs=[window, out], device=DEVICE)
        terms.append(out.numpy().copy())
        windows.append(window.numpy().copy())
    return np.array(terms), np.array(windows)


@pytest.mark.parametrize("seed", [0, 1])
def test_kernel_matches_the_reference_over_random_episodes(seed):
    """Random speeds, command changes, touchdowns (1 in 40 steps), resets (1 in 150, half of them failures) and
    1-s windows (100 steps)."""
    rng = np.random.default_rng(seed)
    k, n = 400, 64
    v_x = rng.uniform(-0.5, 2.5, (k, n)).astype(np.float32)
    v_x_cmd = np.repeat(rng.uniform(0.0, 2.0, (k // 100, n)), 100, axis=0).astype(np.float32)
    touchdown = rng.random((k, n)) < 1 / 40
    done = rng.random((k, n)) < 1 / 150
    terminated = done & (rng.random((k, n)) < 0.5)
    terms, windows = _run(v_x, v_x_cmd, touchdown, done, 100, 0.35, terminated)
    window = np.zeros((n, 2))
    for step in range(k):
        args = (v_x[step], v_x_cmd[step], touchdown[step], done[step], terminated[step], 100, 0.35)
        ref, window = stride_track_np(*args, window)
        np.testing.assert_allclose(terms[step], ref, rtol=1e-5, atol=1e-5)
        np.testing.assert_allclose(windows[step], window, rtol=1e-5, atol=1e-4)
    paid = terms > 0
    assert paid.sum() > 0.02 * k * n  # windows did close
    assert not (paid & terminated).any() and np.all(terms <= 100.0 + 1e-4)  # n steps x at most 1
    assert (paid & done & ~terminated).any()  # a stride closed on a time-out step is paid
    assert np.all(windows[:, :, 1][done] == 0)  # every episode starts with an empty window
    prev_n = np.concatenate([np.zeros((1, n)), windows[:-1, :, 1]])
    assert np.array_equal(paid, (touchdown | (prev_n + 1 >= 100)) & ~terminated)


def test_every_step_is_paid_for_once_on_the_command():
    """On the command every closed window pays 1 per step: over an episode with no reset the payments sum to the
    steps of the closed windows, whichever way touchdowns split them."""
    rng = np.random.default_rng(3)
    k, n = 300, 16
    cmd = np.full((k, n), 1.2, np.float32)
    touchdown = rng.random((k, n)) < 1 / 30
    terms, windows = _run(cmd, cmd, touchdown, np.zeros((k, n), bool), 100, 0.35)
    np.testing.assert_allclose(terms.sum(axis=0) + windows[-1, :, 1], k, rtol=1e-5)


def _stride_profile(offset: float) -> np.ndarray:
    """One 60-step stride at 1.5 m/s + offset in flight with a stance dip of 0.4 m/s for 12 steps (the committed
    hop_forward at 1.5 m/s flies at 1.49 m/s and averages 1.14 m/s in stance: mean 1.42, median 1.49 m/s)."""
    v = np.full(60, 1.5 + offset)
    v[48:] -= 0.4
    return v


def test_the_stride_term_is_best_with_the_mean_speed_on_the_command_where_the_step_kernel_is_not():
    """The per-step kernel is best with most steps on the command, so the stance dip pulls the mean below it; the
    stride term, best with the stride's mean on the command, is what evaluation's mean speed asks for."""
    sigma, cmd = 0.35, 1.5
    offsets = np.linspace(-0.2, 0.3, 101)
    per_step, stride, means = [], [], []
    for c in offsets:
        v = np.tile(_stride_profile(c), 5)[:, None].astype(np.float32)
        touchdown = np.zeros_like(v, dtype=bool)
        touchdown[48::60] = True  # a stride from touchdown to touchdown
        terms, _ = _run(v, np.full_like(v, cmd), touchdown, np.zeros_like(touchdown), 100, sigma)
        stride.append(terms[48 + 60 : 48 + 4 * 60].sum())  # three whole strides
        per_step.append(np.exp(-((v[48 + 60 : 48 + 4 * 60] - cmd) ** 2) / sigma**2).sum())
        means.append(v.mean())
    best_stride, best_step = np.argmax(stride), np.argmax(per_step)
    assert abs(means[best_stride] - cmd) <= 0.005  # the grid's step
    assert means[best_step] - cmd < -0.05  # the per-step kernel's best mean: 0.05 m/s or more slow


def test_env_pays_the_stride_term_at_touchdowns_and_counts_its_weight():
    """In the env's captured step: a window closes exactly on a touchdown or after ``stride_max_s``, never pays on a
    failure, and ``w_vel_stride`` weighs it into the reward."""
    cfg = EnvConfig(num_envs=16, seed=2, reward=RewardConfig(w_vel_stride=2.0, stride_max_s=0.5))
    env = HopEnv(cfg)
    weights = np.array(list(cfg.reward.weights().values()))
    gen = torch.Generator().manual_seed(0)
    prev_n = env.stride_window.numpy()[:, 1].copy()
    on_touchdown = 0
    for _ in range(300):
        throttle = 0.45 + 0.1 * torch.rand((16, 1), generator=gen)  # about hover: the foot comes down now and then
        _, reward, done, _ = env.step(throttle.expand(16, 4) * 2 - 1)
        done = done.numpy().astype(bool)
        term = env.terms.numpy()[:, COL]
        n = env.stride_window.numpy()[:, 1]
        touchdown = env.sim.touchdown.numpy() == 1
        failed = env.terminated.numpy() != 0
        closed = (n == 0) & ~done
        assert np.array_equal(closed, (touchdown | (prev_n + 1 >= 50)) & ~done)
        assert np.all(n[done] == 0) and np.all(term[failed] == 0.0)
        assert np.all(term <= 50 + 1e-3)  # 0.5 s of 10-ms steps, each paid at most 1
        on_touchdown += int((closed & touchdown & (prev_n + 1 < 50)).sum())
        no_stride = env.terms.numpy().copy()
        no_stride[:, COL] = 0.0
        np.testing.assert_allclose(reward.numpy(), no_stride @ weights + 2.0 * term, rtol=1e-4, atol=1e-3)
        prev_n = n.copy()
    assert on_touchdown > 0  # strides that a touchdown closed, not only full windows
