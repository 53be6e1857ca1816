"""The batched env on the CPU: shapes, rewards against the NumPy reference, resets, bad actions."""

import numpy as np
import pytest
import torch
import warp as wp

from hopnewton.env.config import EnvConfig
from hopnewton.env.env import HopEnv
from hopnewton.env.rewards import reward_terms_np


@pytest.fixture(scope="module")
def env():
    return HopEnv(EnvConfig(num_envs=4, seed=3))


def test_step_shapes_and_reward_matches_reference(env):
    env.episode_length_buf = torch.zeros(4, dtype=torch.int32)
    gen = torch.Generator().manual_seed(0)
    env.step(torch.rand(4, 4, generator=gen) * 2 - 1)
    throttle_prev = env.throttle.numpy().copy()
    obs, rew, dones, extras = env.step(torch.rand(4, 4, generator=gen) * 2 - 1)
    assert obs["policy"].shape == (4, 18) and torch.isfinite(obs["policy"]).all()
    assert obs["critic"].shape[0] == 4 and torch.isfinite(obs["critic"]).all()
    assert rew.shape == (4,) and dones.shape == (4,) and extras["time_outs"].dtype == torch.bool
    assert not dones.any()
    s = env.sim
    _, ref = reward_terms_np(
        s.pos_w.numpy(),
        s.quat_w.numpy(),
        s.lin_vel_w.numpy(),
        s.ang_vel_w.numpy(),
        env.thrust_mean.numpy(),
        env.p_elec_mean.numpy(),
        env.p_mech_mean.numpy(),
        env.throttle.numpy(),
        throttle_prev,
        env.v_x_cmd.numpy(),
        env.z_tgt.numpy(),
        env.terminated.numpy(),
        env.sim.contact.numpy(),
        env.sim.leg_q.numpy(),
        env.cfg.reward,
        env.cfg.motor.f_max_n,
    )
    np.testing.assert_allclose(rew.numpy(), ref, rtol=1e-4, atol=1e-4)
    # Returned tensors are copies: a further step must not change them.
    before = obs["policy"].clone()
    env.step(torch.zeros(4, 4))
    torch.testing.assert_close(obs["policy"], before)


def test_timed_out_env_is_reset(env):
    env.episode_length_buf = torch.tensor([env.max_episode_length - 1, 5, 5, 5], dtype=torch.int32)
    obs, _, dones, extras = env.step(torch.zeros(4, 4))
    assert dones.tolist() == [1, 0, 0, 0]
    assert extras["time_outs"].tolist() == [True, False, False, False]
    assert env.episode_length_buf.tolist()[0] == 0
    o = obs["policy"][0]
    lo, hi = env.cfg.init_z_range
    assert lo <= o[0] <= hi  # z of a fresh initial state
    assert torch.all(o[11:15] == 0)  # no previous action after a reset
    assert len(extras["log"]["Episode_Term/manifold"]) == 1


def test_nan_actions_are_counted_and_never_reach_physics(env):
    env.episode_length_buf = torch.zeros(4, dtype=torch.int32)
    actions = torch.zeros(4, 4)
    actions[1, 2] = float("nan")
    actions[2, 0] = float("inf")
    actions[0, 1] = 1.5  # clipped to throttle 1
    actions[3, :] = -7.0  # clipped to throttle 0
    obs, rew, _, extras = env.step(actions)
    log = extras["log"]
    assert log["Health/nonfinite_actions"].item() == pytest.approx(2 / 16)
    assert log["Health/clipped_actions"].item() == pytest.approx(5 / 16)
    assert "Health/bad_actions" not in log
    assert torch.isfinite(obs["policy"]).all() and torch.isfinite(rew).all()
    assert env.throttle.numpy()[1, 2] == 0.0 and env.throttle.numpy()[0, 1] == 1.0
    # Per step, not cumulative: a clean step logs zero.
    _, _, _, extras = env.step(torch.zeros(4, 4))
    assert extras["log"]["Health/nonfinite_actions"].item() == 0.0
    assert extras["log"]["Health/clipped_actions"].item() == 0.0


def test_nonfinite_state_resets_and_counts(env):
    env.episode_length_buf = torch.zeros(4, dtype=torch.int32)
    q = np.tile(np.array([0, 0, 0.4, 0, 0, 0, 1, 0], np.float32), (4, 1))
    q[3, 2] = np.nan
    mask = wp.array(np.array([False, False, False, True]), dtype=wp.bool)
    env.sim.reset(mask, wp.array(q, dtype=float), wp.array(np.zeros((4, 7), np.float32), dtype=float))
    before = int(env.nonfinite.numpy()[3])
    obs, rew, dones, extras = env.step(torch.zeros(4, 4))
    assert dones[3] == 1 and not extras["time_outs"][3]
    assert torch.isfinite(rew).all() and rew[3] == -env.cfg.reward.w_termination
    assert all(torch.isfinite(v).all() for v in extras["log"].values())
    assert int(env.nonfinite.numpy()[3]) == before + 1
    assert torch.isfinite(obs["policy"]).all()
    obs, _, _, _ = env.step(torch.zeros(4, 4))
    assert torch.isfinite(obs["policy"]).all()


def test_bad_env_config():
    with pytest.raises(ValueError, match="num_envs"):
        EnvConfig(num_envs=0)


def test_mass_scale_reaches_the_solver():
    """A 20 % heavier body sinks under the nominal hover thrust; the nominal one holds altitude."""
    cfg = EnvConfig(num_envs=2, seed=0)
    cfg.randomization.enabled = False
    env = HopEnv(cfg)
    env.set_physical_parameters(np.array([1.2, 1.0]), np.array([1.0, 1.0]))
    q = np.tile(np.array([0, 0, 0.5, 0, 0, 0, 1, 0], np.float32), (2, 1))
    mask = wp.array(np.ones(2, bool), dtype=wp.bool)
    env.sim.reset(mask, wp.array(q, dtype=float), wp.array(np.zeros((2, 7), np.float32), dtype=float))
    env.sim.rotor_thrust_n.fill_(env.sim.asset.total_mass_kg * 9.81 / 4)
    for _ in range(20):
        env.sim.step()
    z = env.sim.pos_w.numpy()[:, 2]
    assert abs(z[1] - 0.5) < 2e-3
    assert z[0] < 0.5 - 0.02  # 0.2 x 0.089 kg extra: ~1.8 m/s^2 down for 0.2 s


def _drop(dampratios, v0=-1.0, z0: float = 0.35, steps: int = 150):
    """Unpowered vertical drops, one env per contact damping ratio (``v0``: one start speed, or one per env): (highest
    body COM, highest foot point after the first touchdown) [m]."""
    n = len(dampratios)
    cfg = EnvConfig(num_envs=n, seed=0)
    cfg.randomization.enabled = False
    env = HopEnv(cfg)
    env.set_physical_parameters(np.ones(n), np.asarray(dampratios, np.float32))
    q = np.tile(np.array([0, 0, z0, 0, 0, 0, 1, 0], np.float32), (n, 1))
    qd = np.zeros((n, 7), np.float32)
    qd[:, 2] = v0
    env.sim.reset(wp.array(np.ones(n, bool), dtype=wp.bool), wp.array(q, dtype=float), wp.array(qd, dtype=float))
    env.sim.rotor_thrust_n.zero_()
    touched = np.zeros(n, bool)
    body, foot = np.zeros(n), np.zeros(n)
    for _ in range(steps):
        env.sim.step()
        touched |= env.sim.contact.numpy() == 1
        body = np.maximum(body, env.sim.pos_w.numpy()[:, 2])
        foot = np.where(touched, np.maximum(foot, env.sim.foot_height.numpy()), foot)
    assert touched.all()
    return body, foot


def test_contact_damping_reaches_the_solver():
    """The damping ratio changes mujoco_warp's contact, not only the env's array: at 0.1 the foot rebounds 3.3x as
    high as at 1.0 (0.69 against 0.21 m, measured with the asset's 4 ms contact; from 0.2 to 1.0 the rebound moves
    by 6 % only, docs/MODEL.md §4)."""
    _, foot = _drop([0.1, 1.0])
    assert foot[0] > 2.0 * foot[1]


def test_drop_gains_no_energy_at_the_evaluated_restitutions():
    """From 0.35 m at -1 m/s (specific energy 0.401 m) the body never rises above its starting energy for the
    damping ratios evaluation uses (restitution 0.3 and 0; docs/MODEL.md)."""
    from hopnewton.eval.rollout import restitution_to_dampratio

    body, _ = _drop([restitution_to_dampratio(0.3), 0.6, 1.0])
    assert (body <= 0.35 + 1.0 / (2 * 9.81) + 1e-3).all()


def test_drop_gains_no_energy_over_the_training_randomization():
    """No passive drop at -1, -2 or -3 m/s gains energy at any contact damping ratio of the training randomization
    (its floor, points inside, its top) nor down to 0.2 (docs/MODEL.md §4: the asset's former 2 ms contact rose to
    0.63 m from 0.401 m of specific energy at 0.3, and 2.3 m at 0.2). One env per (speed, ratio)."""
    lo, hi = EnvConfig().randomization.contact_dampratio
    ratios = [0.2, 0.25, lo, 0.33, 0.36, 0.5, hi]
    cases = [(v0, r) for v0 in (-1.0, -2.0, -3.0) for r in ratios]
    v0 = np.array([v for v, _ in cases])
    body, _ = _drop([r for _, r in cases], v0=v0, steps=200)
    start_energy = 0.35 + v0**2 / (2 * 9.81)
    gained = {c: round(float(b), 3) for c, b, e in zip(cases, body, start_energy, strict=True) if b > e + 1e-3}
    assert not gained, f"(v0, damping ratio): highest body COM above the start energy: {gained}"
