"""What the env and its exported policy promise as a whole: graph replay = eager launches, seeded determinism,
masked resets that touch only the done envs, checkpoints that resume the identical update, and one action mapping
in the env, the TorchScript export and the ONNX export."""

import copy
import dataclasses
import json

import numpy as np
import pytest
import torch

import tasks
from hopnewton.env.config import EnvConfig
from hopnewton.env.env import HopEnv
from hopnewton.rl.export import actions_to_throttle

N = 6
STEPS = 60


def _cfg(**kw) -> EnvConfig:
    return EnvConfig(num_envs=N, seed=11, command_resample_s=0.2, **kw)


def _roll(env: HopEnv, steps: int = STEPS, timeout_at: dict[int, list[int]] | None = None):
    """Random actions from a fixed generator; ``timeout_at[k]`` lists envs forced to time out at step k."""
    gen = torch.Generator().manual_seed(5)
    obs, rewards, dones = [], [], []
    for k in range(steps):
        if timeout_at and k in timeout_at:
            length = env.episode_length_buf.clone()
            length[timeout_at[k]] = env.max_episode_length - 1
            env.episode_length_buf = length
        o, r, d, _ = env.step(torch.rand(N, 4, generator=gen) * 2.4 - 1.2)
        obs.append(o["policy"])
        rewards.append(r)
        dones.append(d)
    return torch.stack(obs), torch.stack(rewards), torch.stack(dones)


def test_graph_replay_equals_eager_launches_through_resets():
    resets = {10: [0, 3], 35: [1]}
    graph = _roll(HopEnv(_cfg(use_graph=True)), timeout_at=resets)
    eager = _roll(HopEnv(_cfg(use_graph=False)), timeout_at=resets)
    assert graph[2].sum() >= 3  # the forced resets (and any falls) happened
    for a, b in zip(graph, eager, strict=True):
        torch.testing.assert_close(a, b, rtol=0, atol=0)


def test_same_seed_same_rollout_other_seed_another():
    a = _roll(HopEnv(_cfg()))
    b = _roll(HopEnv(_cfg()))
    c = _roll(HopEnv(dataclasses.replace(_cfg(), seed=12)))
    for x, y in zip(a, b, strict=True):
        torch.testing.assert_close(x, y, rtol=0, atol=0)
    assert not torch.equal(a[0], c[0])


PER_ENV_BUFFERS = (
    "throttle_prev", "omega", "v_x_cmd", "z_tgt", "episode_length", "flight", "apex_count", "ep_terms", "ep_metrics",
    "motor_gain", "obs", "critic_extra", "reward", "terms",
)  # fmt: skip


def test_masked_reset_touches_only_the_done_envs():
    ref, env = HopEnv(_cfg()), HopEnv(_cfg())
    _roll(ref, steps=20)
    _roll(env, steps=20)
    length = env.episode_length_buf.clone()
    length[2] = env.max_episode_length - 1  # env 2 times out on the next step
    env.episode_length_buf = length
    ref.episode_length_buf = ref.episode_length_buf.clone()
    act = torch.full((N, 4), 0.1)
    ref.step(act)
    _, _, dones, _ = env.step(act)
    assert dones.tolist() == [0, 0, 1, 0, 0, 0] or bool(dones[2])
    others = [i for i in range(N) if i != 2 and not dones[i]]
    for name in PER_ENV_BUFFERS:
        a, b = getattr(ref, name).numpy(), getattr(env, name).numpy()
        np.testing.assert_array_equal(a[others], b[others], err_msg=name)
    assert env.episode_length.numpy()[2] == 0
    for name in ("throttle_prev", "omega", "ep_terms", "ep_metrics", "flight", "apex_count"):
        assert not np.any(getattr(env, name).numpy()[2]), name
    lo, hi = env.cfg.init_z_range
    assert lo <= env.sim.pos_w.numpy()[2, 2] <= hi + 0.05  # a fresh initial state (one step after the reset)


def _copy_rollout(src, dst) -> None:
    """Every tensor of rsl-rl's RolloutStorage ``src`` (and its tuple of distribution parameters) into ``dst``."""
    for name, value in vars(src).items():
        if isinstance(value, torch.Tensor) or hasattr(value, "batch_size"):  # a tensor or a TensorDict
            getattr(dst, name).copy_(value)
        elif isinstance(value, tuple) and value and all(isinstance(v, torch.Tensor) for v in value):
            setattr(dst, name, tuple(v.clone() for v in value))


def test_checkpoint_round_trip_gives_the_identical_next_update(tmp_path):
    import contextlib
    import io

    from hopnewton.rl.runner import HopRunner

    env_cfg, ppo = tasks.load("hop_forward")
    env_cfg.num_envs = 8
    ppo["num_steps_per_env"] = 8
    with contextlib.redirect_stdout(io.StringIO()):
        a = HopRunner(HopEnv(env_cfg), copy.deepcopy(ppo), str(tmp_path / "a"), "cpu")
        a.learn(num_learning_iterations=2)  # optimizer moments, normalizer statistics, adaptive learning rate
        a.save(str(tmp_path / "ck.pt"))
        b = HopRunner(HopEnv(copy.deepcopy(env_cfg)), copy.deepcopy(ppo), None, "cpu")
        b.load(str(tmp_path / "ck.pt"))
    assert b.alg.learning_rate == a.alg.learning_rate
    _copy_rollout(a.alg.storage, b.alg.storage)  # the same rollout in both
    torch.manual_seed(3)
    loss_a = a.alg.update()
    torch.manual_seed(3)
    loss_b = b.alg.update()
    assert loss_a == loss_b
    sa, sb = a.alg.get_policy().state_dict(), b.alg.get_policy().state_dict()
    assert sa.keys() == sb.keys()
    for name in sa:
        torch.testing.assert_close(sa[name], sb[name], rtol=0, atol=0, msg=name)


def test_nonfinite_and_out_of_range_actions_map_alike_in_env_and_export():
    env = HopEnv(EnvConfig(num_envs=2, seed=0))
    actions = torch.tensor([[float("nan"), float("inf"), -float("inf"), 3.0], [-3.0, 0.5, -1.0, 1.0]])
    env.step(actions)
    torch.testing.assert_close(torch.as_tensor(env.throttle.numpy()), actions_to_throttle(actions))
    assert actions_to_throttle(actions)[0].tolist() == [0.0, 0.0, 0.0, 1.0]


def test_onnx_and_torchscript_exports_agree():
    onnxruntime = pytest.importorskip("onnxruntime")
    from hopnewton import REPO_ROOT

    exported = REPO_ROOT / "models" / "hop_forward" / "exported"
    meta = json.loads((exported / "metadata.json").read_text())
    jit = torch.jit.load(str(exported / "policy.pt"), map_location="cpu")
    session = onnxruntime.InferenceSession(str(exported / "policy.onnx"), providers=["CPUExecutionProvider"])
    obs = torch.randn(32, meta["obs_dim"], generator=torch.Generator().manual_seed(0))
    obs[:, 0] = obs[:, 0].abs()  # heights are positive
    out_onnx = session.run(None, {session.get_inputs()[0].name: obs.numpy()})[0]
    with torch.no_grad():
        out_jit = jit(obs).numpy()
    np.testing.assert_allclose(out_onnx, out_jit, atol=1e-5)
    assert out_jit.min() >= 0.0 and out_jit.max() <= 1.0


def test_training_logs_the_apex_evaluation_measures():
    """The env's episode apex error (Metrics/apex_error) uses evaluation's apex: the highest point of each flight
    between liftoff and touchdown. Over a rollout without resets, the env's running sum equals the one computed
    from the recorded trajectory by hopnewton.eval.metrics.find_apexes."""
    from hopnewton import REPO_ROOT
    from hopnewton.apps.evaluate import parse_args
    from hopnewton.eval.metrics import find_apexes
    from hopnewton.eval.policies import make_policy, resolve_policy
    from hopnewton.eval.rollout import build_env_config, make_env, rollout

    args = parse_args(["--checkpoint", str(REPO_ROOT / "models" / "hop_in_place" / "model_279.pt"), "--vx", "0"])
    source = resolve_policy(args.checkpoint)
    env_cfg = build_env_config(source, args, 4, (0.0, 0.0), 0.45)
    env = make_env(env_cfg, args)
    traj = rollout(env, make_policy(source, env), 250, np.zeros(4), np.full(4, 0.45))
    assert not traj.done.any()
    count, err = env.apex_count.numpy(), env.ep_metrics.numpy()[:, 2]
    for i in range(4):
        _, heights = find_apexes(traj, i)
        assert count[i] == len(heights) >= 2
        assert err[i] == pytest.approx(np.sum(np.abs(np.array(heights) - 0.45)), rel=1e-5)
