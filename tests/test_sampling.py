"""The env's random draws: every reset, command resample and evaluation start covers its documented range, and no
two draws are correlated.

Each quantity is a uniform draw, so over N independent resets its sample correlation with any other draw is about
normal with standard deviation 1 / sqrt(N). The bound ``CORR_BOUND`` is 4.5 of those at N = 4096 (0.070): a false
alarm on one pair of independent draws has probability 7e-6, and the defect these tests were written for (a
``@wp.func`` that took the RNG state by value, so every draw of one reset returned the same number) gives 1.0.
Coverage is a Kolmogorov-Smirnov distance to the uniform distribution on the documented range, below
1.63 / sqrt(N) (the 1 % critical value), plus both ends reached within 1 % of the range.
"""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import pytest
import warp as wp

import tasks
from hopnewton.env.env import HopEnv
from hopnewton.env.randomize import resample_commands_kernel, sample_reset_inputs, sample_reset_kernel

N = 4096
CORR_BOUND = 4.5 / np.sqrt(N)
KS_BOUND = 1.63 / np.sqrt(N)


def _config():
    cfg, _ = tasks.load("hop_forward")
    cfg.randomization.enabled = True
    return cfg


def _launch_reset(cfg, counter: int, n: int = N, seed: int | None = None) -> dict[str, np.ndarray]:
    """One ``sample_reset_kernel`` launch over ``n`` done envs at the given reset counter: each draw it makes."""
    dev = "cpu"
    zeros = lambda shape, dtype=float: wp.zeros(shape, dtype=dtype, device=dev)  # noqa: E731
    q, qd = zeros((n, 8)), zeros((n, 7))
    vx, z, gain = zeros(n), zeros(n), zeros((n, 4))
    done = wp.array(np.ones(n, bool), dtype=wp.bool, device=dev)
    counter_arr = wp.array([counter], dtype=wp.int32, device=dev)
    top = wp.array([cfg.vx_cmd_range[1]], dtype=float, device=dev)  # the whole range (curriculum at its top)
    if seed is not None:
        cfg = dataclasses.replace(cfg, seed=seed)
    wp.launch(
        sample_reset_kernel,
        dim=n,
        inputs=sample_reset_inputs(cfg, done, counter_arr, top),
        outputs=[q, qd, vx, z, gain, zeros((n, 4)), zeros((n, 4)), zeros(n, wp.int32), zeros(n, wp.vec3)],
        device=dev,
    )
    return _reset_draws(q.numpy(), qd.numpy(), vx.numpy(), z.numpy(), gain.numpy())


def _reset_draws(q, qd, vx, z, gain=None) -> dict[str, np.ndarray]:
    """The independent draws of a reset, recovered from its outputs. The attitude is q_yaw(psi) * q_tilt(axis
    (cos a, sin a, 0), angle theta), so w = cos(psi/2) cos(theta/2) and q_z = sin(psi/2) cos(theta/2)."""
    qx, qy, qz, qw = q[:, 3], q[:, 4], q[:, 5], q[:, 6]
    psi = 2.0 * np.arctan2(qz, qw)
    theta = 2.0 * np.arccos(np.clip(np.hypot(qw, qz), 0.0, 1.0))
    # q_tilt = q_yaw^-1 q: its x, y are sin(theta/2) (cos a, sin a)
    c, s = np.cos(psi / 2), np.sin(psi / 2)
    tx, ty = c * qx + s * qy, c * qy - s * qx
    out = {
        "v_x_cmd": vx,
        "z_tgt": z,
        "yaw": psi,
        "tilt": theta,
        "tilt_axis": np.mod(np.arctan2(ty, tx), 2 * np.pi),
        "init_z": q[:, 2],
        "init_vz": qd[:, 2],
        "rate_x": qd[:, 3],
        "rate_y": qd[:, 4],
        "rate_z": qd[:, 5],
    }
    # v_x(0) = v_x_cmd * fraction: recoverable where the command is not ~0 (all but ~1e-3 of the envs)
    out["init_vx_fraction"] = np.where(vx > 1e-3, qd[:, 0] / np.maximum(vx, 1e-3), 0.5)
    if gain is not None:
        out.update({f"gain_{i}": gain[:, i] for i in range(4)})
    return out


def _ranges(cfg) -> dict[str, tuple[float, float]]:
    rc = cfg.randomization
    r = {
        "v_x_cmd": cfg.vx_cmd_range,
        "z_tgt": cfg.z_tgt_range,
        "yaw": (-cfg.init_yaw_rad, cfg.init_yaw_rad),
        "tilt": (0.0, cfg.init_tilt_rad),
        "tilt_axis": (0.0, 2 * np.pi),
        "init_z": cfg.init_z_range,
        "init_vz": cfg.init_vz_range,
        "init_vx_fraction": cfg.init_vx_fraction,
    }
    r.update({f"rate_{a}": (-cfg.init_rate_rad_s, cfg.init_rate_rad_s) for a in "xyz"})
    r.update({f"gain_{i}": rc.motor_gain for i in range(4)})
    return r


def _assert_uniform(name: str, x: np.ndarray, lo: float, hi: float) -> None:
    x = np.sort(np.asarray(x, np.float64))
    span = hi - lo
    assert lo - 1e-5 * span <= x[0] and x[-1] <= hi + 1e-5 * span, f"{name} outside [{lo}, {hi}]"
    assert x[0] - lo < 0.01 * span and hi - x[-1] < 0.01 * span, f"{name} does not reach both ends of [{lo}, {hi}]"
    cdf = (x - lo) / span
    i = np.arange(1, len(x) + 1) / len(x)
    ks = max(np.max(i - cdf), np.max(cdf - (i - 1.0 / len(x))))
    assert ks < KS_BOUND, f"{name}: KS distance {ks:.4f} to uniform on [{lo}, {hi}] (bound {KS_BOUND:.4f})"


def _assert_uncorrelated(draws: dict[str, np.ndarray], bound: float = CORR_BOUND) -> None:
    bad = []
    for a, b in itertools.combinations(sorted(draws), 2):
        r = np.corrcoef(draws[a], draws[b])[0, 1]
        if not abs(r) < bound:
            bad.append(f"{a}~{b} {r:+.3f}")
    assert not bad, f"correlated draws (|corr| >= {bound:.3f}): " + ", ".join(bad)


def test_reset_draws_cover_their_ranges():
    cfg = _config()
    draws = _launch_reset(cfg, counter=0)
    ranges = _ranges(cfg)
    assert set(draws) == set(ranges)  # every documented draw is checked
    for name, x in draws.items():
        _assert_uniform(name, x, *ranges[name])


def test_reset_draws_are_uncorrelated():
    _assert_uncorrelated(_launch_reset(_config(), counter=0))


def test_reset_draws_differ_between_resets_and_seeds():
    """The same env at the next reset (the counter moved), or under another seed, draws afresh."""
    cfg = _config()
    first = _launch_reset(cfg, counter=0)
    for other in (_launch_reset(cfg, counter=1), _launch_reset(cfg, counter=0, seed=cfg.seed + 1)):
        for name in first:
            r = np.corrcoef(first[name], other[name])[0, 1]
            assert abs(r) < CORR_BOUND, f"{name}: corr {r:+.3f} with the same env's other reset"


def test_resampled_commands_cover_the_box_and_are_independent():
    """Mid-episode resampling: v_x_cmd and z_tgt over the whole box, uncorrelated with each other and with the
    reset draws of the same envs at the same counter."""
    cfg = _config()
    every = 500
    vx, z = wp.zeros(N, dtype=float, device="cpu"), wp.zeros(N, dtype=float, device="cpu")
    wp.launch(
        resample_commands_kernel,
        dim=N,
        inputs=[
            cfg.seed,
            wp.array([0], dtype=wp.int32, device="cpu"),
            wp.array(np.full(N, every, np.int32), dtype=wp.int32, device="cpu"),
            every,
            wp.vec2(*cfg.vx_cmd_range),
            wp.array([cfg.vx_cmd_range[1]], dtype=float, device="cpu"),
            wp.vec2(*cfg.z_tgt_range),
        ],
        outputs=[vx, z],
        device="cpu",
    )
    resampled = {"v_x_cmd'": vx.numpy(), "z_tgt'": z.numpy()}
    _assert_uniform("v_x_cmd'", resampled["v_x_cmd'"], *cfg.vx_cmd_range)
    _assert_uniform("z_tgt'", resampled["z_tgt'"], *cfg.z_tgt_range)
    _assert_uncorrelated({**resampled, **_launch_reset(cfg, counter=0)})


@pytest.fixture(scope="module")
def eval_env():
    """An env as evaluation builds it (rollout.build_env_config) over the grid's command box, randomization on."""
    from hopnewton.eval.policies import PolicySource
    from hopnewton.eval.rollout import build_env_config
    from hopnewton.eval.settings import EvalArgs

    cfg = _config()
    source = PolicySource(kind="zero", label="zero", task="hop_forward")
    args = EvalArgs(policy="zero", randomize=True, device="cpu")
    env_cfg = build_env_config(source, args, 512, cfg.vx_cmd_range, cfg.z_tgt_range)
    return HopEnv(env_cfg)


def test_evaluation_starts_cover_their_ranges_and_are_uncorrelated(eval_env):
    """Evaluation's starts (HopEnv's first reset of every env, which the rollout starts from): the start state and
    the per-rotor gains cover their ranges, uncorrelated, with the forward speed zero as evaluation sets it."""
    env = eval_env
    cfg = env.cfg
    n = env.num_envs
    draws = _reset_draws(
        env.reset_q.numpy(), env.reset_qd.numpy(), env.v_x_cmd.numpy(), env.z_tgt.numpy(), env.motor_gain.numpy()
    )
    assert np.all(env.reset_qd.numpy()[:, 0] == 0.0)
    draws.pop("init_vx_fraction", None)
    ranges = _ranges(cfg)
    bound = 4.5 / np.sqrt(n)
    for name, x in draws.items():
        lo, hi = ranges[name]
        # n = 512 here: the ends within 2 % of the range (each missed with probability 3e-5)
        x = np.sort(x)
        assert lo - 1e-5 <= x[0] and x[0] - lo < 0.02 * (hi - lo) and hi - x[-1] < 0.02 * (hi - lo), name
    _assert_uncorrelated(draws, bound)
    # the startup randomization of body mass and contact damping (NumPy's generator), against the kernel's draws
    physical = {"mass_scale": env.mass_scale.numpy(), "dampratio": env.dampratio.numpy()}
    _assert_uncorrelated({**physical, **draws}, bound)
    rc = cfg.randomization
    for name, (lo, hi) in (("mass_scale", rc.mass_scale), ("dampratio", rc.contact_dampratio)):
        x = physical[name]
        assert lo - 1e-6 <= x.min() and x.max() <= hi + 1e-6, name
        assert x.min() - lo < 0.02 * (hi - lo) and hi - x.max() < 0.02 * (hi - lo), name
