"""The forward-speed command curriculum: its promotion rule, the kernels' use of its bound, and its checkpointing."""

import dataclasses

import numpy as np
import pytest
import torch

from hopnewton.env.config import EnvConfig
from hopnewton.env.curriculum import CommandCurriculum, CurriculumTracker
from hopnewton.env.env import HopEnv

N = 256
DT = 0.01


def _tracker(**kw):
    cfg = CommandCurriculum(**{"enabled": True, "min_samples": 1000, "check_every_steps": 4, **kw})
    return CurriculumTracker(cfg, (0.0, 2.0), DT, resample_steps=500, bound=torch.zeros(1))


def _feed(tracker, steps, vx_error=0.05, contact=0.2, falls_per_step=0, cmd=None):
    """Steps with every env commanded at the current bound and settled (episode_length 200)."""
    gen = torch.Generator().manual_seed(0)
    for _ in range(steps):
        v_cmd = torch.full((N,), tracker.vx_cmd_max if cmd is None else cmd)
        contact_t = (torch.rand(N, generator=gen) < contact).to(torch.int32)
        terminated = torch.zeros(N, dtype=torch.int32)
        terminated[:falls_per_step] = 1
        done = terminated.bool()
        tracker.update(v_cmd + vx_error, v_cmd, contact_t, terminated, done, torch.full((N,), 200, dtype=torch.int32))


def test_promotes_a_hopping_policy_that_tracks_its_top_band():
    t = _tracker()
    assert t.vx_cmd_max == pytest.approx(0.25)
    _feed(t, 4)  # 4 x 256 settled samples: one decision
    assert t.vx_cmd_max == pytest.approx(0.5) and t.promotions == 1
    _feed(t, 100)
    assert t.vx_cmd_max == pytest.approx(2.0)  # clamped at the range's top


@pytest.mark.parametrize(
    "kw",
    [
        {"vx_error": 0.15},  # 0.15 m/s slow: what a policy still at the previous bound gives
        {"vx_error": -0.15},  # 0.15 m/s fast
        {"contact": 0.0},  # flies to the command
        {"falls_per_step": 1},  # 1 of 256 envs falls every 10 ms: 0.39 falls per env-second
    ],
)
def test_holds_a_policy_that_misses_a_criterion(kw):
    t = _tracker()
    _feed(t, 40, **kw)
    assert t.vx_cmd_max == pytest.approx(0.25) and t.promotions == 0


def test_holds_a_policy_that_flies_with_its_foot_down_now_and_then():
    """10 % of the steps in contact, as in the H200 run's training, but in one 0.3 s contact every 3 s (0.33 Hz);
    the same fraction in 0.1 s contacts every second (1 Hz) hops."""

    def feed(t, period, down):
        v_cmd = torch.full((N,), t.vx_cmd_max)
        for k in range(3000):
            contact = torch.full((N,), int(k % period < down), dtype=torch.int32)
            zero = torch.zeros(N, dtype=torch.int32)
            t.update(v_cmd, v_cmd, contact, zero, zero.bool(), torch.full((N,), 200, dtype=torch.int32))

    flyer, hopper = (
        _tracker(min_samples=300 * N, check_every_steps=300),
        _tracker(min_samples=300 * N, check_every_steps=300),
    )
    feed(flyer, 300, 30)
    feed(hopper, 100, 10)
    assert flyer.vx_cmd_max == pytest.approx(0.25) and flyer.judged["hop_hz"] == pytest.approx(1 / 3, rel=0.02)
    assert flyer.judged["contact_fraction"] == pytest.approx(0.1)
    assert hopper.promotions >= 1 and hopper.judged["hop_hz"] == pytest.approx(1.0, rel=0.02)


def test_a_run_saved_before_the_hop_test_continues_without_it():
    from hopnewton.util.config_tree import from_jsonable

    saved = {"enabled": True, "start_vx": 0.25}  # a config.json of a run made before min_hop_hz existed
    assert from_jsonable(CommandCurriculum(), saved).min_hop_hz == 0.0
    assert CommandCurriculum().min_hop_hz == 1.0


def test_judges_only_the_settled_top_band():
    t = _tracker()
    _feed(t, 40, vx_error=0.0, cmd=0.05)  # perfect, but below the top half of the last step
    assert t.vx_cmd_max == pytest.approx(0.25)
    t2 = _tracker()
    cmd = torch.full((N,), 0.25)
    for _ in range(40):  # at the bound but right after a command change (phase 10 steps < settle 100)
        t2.update(cmd, cmd, torch.ones(N), torch.zeros(N), torch.zeros(N, dtype=torch.bool), torch.full((N,), 510))
    assert t2.vx_cmd_max == pytest.approx(0.25)


def test_state_round_trip_and_disabled():
    t = _tracker()
    _feed(t, 8)
    t2 = _tracker()
    t2.load_state_dict(t.state_dict())
    assert t2.vx_cmd_max == t.vx_cmd_max == pytest.approx(0.75)
    off = CurriculumTracker(CommandCurriculum(), (0.0, 2.0), DT, 500, torch.zeros(1))  # the default: off
    assert off.vx_cmd_max == 2.0
    _feed(off, 8, vx_error=0.0)
    assert off.vx_cmd_max == 2.0


@pytest.mark.parametrize("bad", [{"step_vx": 0.0}, {"min_samples": 2.5}, {"max_vx_error": float("nan")}])
def test_bad_curriculum_config(bad):
    with pytest.raises(ValueError, match="curriculum"):
        EnvConfig(curriculum=CommandCurriculum(**bad))


def _commands_after_resets(env, steps=3):
    seen = []
    for _ in range(steps):
        env.episode_length_buf = torch.full((env.num_envs,), env.max_episode_length - 1, dtype=torch.int32)
        env.step(torch.zeros(env.num_envs, 4))  # every env times out and samples a new command
        seen.append(env.v_x_cmd.numpy().copy())
    return np.concatenate(seen)


def test_env_samples_commands_under_the_bound_and_sees_its_changes():
    cfg = EnvConfig(num_envs=64, seed=5, command_resample_s=0.0, curriculum=CommandCurriculum(enabled=True))
    env = HopEnv(cfg)  # the step is a captured graph: the bound must reach it through the device array
    assert env.curriculum.vx_cmd_max == pytest.approx(0.25)
    cmds = _commands_after_resets(env)
    assert cmds.max() <= 0.25 + 1e-6 and cmds.min() >= 0.0 and cmds.max() > 0.15
    env.curriculum.bound.fill_(1.5)
    cmds = _commands_after_resets(env)
    assert cmds.max() <= 1.5 + 1e-6 and cmds.max() > 1.0
    off = HopEnv(dataclasses.replace(cfg, curriculum=CommandCurriculum(enabled=False)))
    assert _commands_after_resets(off).max() > 1.5


def test_resume_restores_the_level_and_init_from_does_not(tmp_path):
    from hopnewton.apps.train import main

    root = tmp_path / "logs"
    args = ["--task", "hop_forward", "--num-envs", "8", "--max-iterations", "1", "--device", "cpu", "--no-final-eval"]
    args += ["--log-root", str(root), "--from-scratch", "env.curriculum.enabled=True"]
    assert main(args) == 0
    start = __import__("tasks").load("hop_forward")[0].curriculum.start_vx  # the task's first bound (0.5 m/s)
    (run,) = root.glob("hop_forward/*")
    ckpt = torch.load(run / "model_0.pt", map_location="cpu", weights_only=False)
    assert ckpt["infos"]["curriculum"]["vx_cmd_max"] == pytest.approx(start)
    ckpt["infos"]["curriculum"]["vx_cmd_max"] = 1.25
    torch.save(ckpt, tmp_path / "level.pt")

    from hopnewton.rl.runner import HopRunner

    env_cfg, ppo_cfg = __import__("tasks").load("hop_forward")
    env_cfg.num_envs = 8
    env_cfg.curriculum.enabled = True
    runner = HopRunner(HopEnv(env_cfg), ppo_cfg, None, "cpu")
    runner.load(str(tmp_path / "level.pt"), load_cfg={"actor": True, "critic": True})
    assert runner.env.curriculum.vx_cmd_max == pytest.approx(start)  # a weights-only start begins at the start
    runner.load(str(tmp_path / "level.pt"))
    assert runner.env.curriculum.vx_cmd_max == pytest.approx(1.25)


def test_energy_curriculum_holds_the_waste_scale_until_the_top_then_ramps_it_to_one():
    """Speed first, then efficiency: the factor on w_waste stays at ``waste_start_scale`` while the bound climbs, and
    rises linearly to 1 over ``waste_ramp_steps`` control steps from the check that found the bound at the top."""
    t = _tracker(waste_start_scale=0.4, waste_ramp_steps=40)
    assert float(t.waste_scale[0]) == pytest.approx(0.4)
    _feed(t, 4, vx_error=0.15)  # held at 0.25 m/s
    assert float(t.waste_scale[0]) == pytest.approx(0.4) and t.top_steps == 0
    while t.vx_cmd_max < 2.0:  # promoted every 4 steps: 0.25 -> 2.0 m/s
        _feed(t, 4)
        assert t.vx_cmd_max == 2.0 or float(t.waste_scale[0]) == pytest.approx(0.4)
    seen = []
    for _ in range(12):
        _feed(t, 4)
        seen.append(float(t.waste_scale[0]))
    np.testing.assert_allclose(seen, np.minimum(1.0, 0.4 + 0.6 * np.arange(1, 13) * 4 / 40), rtol=1e-6)
    t2 = _tracker(waste_start_scale=0.4, waste_ramp_steps=40)
    t2.load_state_dict({"vx_cmd_max": 2.0, "promotions": 7, "top_steps": 20})  # a resume halfway up the ramp
    assert float(t2.waste_scale[0]) == pytest.approx(0.7)
    t2.load_state_dict({"vx_cmd_max": 2.0, "promotions": 7})  # a checkpoint saved before the energy curriculum
    assert float(t2.waste_scale[0]) == pytest.approx(0.4)


def test_energy_curriculum_ramp_starts_at_its_margin_below_the_top_and_is_off_by_default():
    t = _tracker(waste_start_scale=0.0, waste_ramp_steps=8, waste_ramp_margin_vx=0.5)
    while t.vx_cmd_max < 1.5:
        assert float(t.waste_scale[0]) == 0.0
        _feed(t, 4)
    _feed(t, 4, vx_error=0.15)  # held at 1.5 m/s, within the margin: ramping
    assert t.vx_cmd_max == pytest.approx(1.5) and float(t.waste_scale[0]) == pytest.approx(0.5)
    plain = _tracker()  # waste_start_scale 1: no energy curriculum
    _feed(plain, 40)
    assert float(plain.waste_scale[0]) == 1.0
    off = CurriculumTracker(CommandCurriculum(waste_start_scale=0.2), (0.0, 2.0), DT, 500, torch.zeros(1))
    assert off.waste_scale_now() == 1.0  # the curriculum off (as in every evaluation): the full waste weight


def test_linear_speed_cost_waits_for_the_bound_then_stays_on():
    """``vel_err_from_vx``: the factor on w_vel_err is 0 until the bound reaches it, then 1 for good (and on resume);
    1 from the start with the field at 0 or the curriculum off."""
    t = _tracker(vel_err_from_vx=1.0)
    seen = [(t.vx_cmd_max, float(t.vel_err_scale[0]))]
    while t.vx_cmd_max < 2.0:
        _feed(t, 4)
        seen.append((t.vx_cmd_max, float(t.vel_err_scale[0])))
    assert [s for _, s in seen] == [0.0 if b < 1.0 - 1e-6 else 1.0 for b, _ in seen]
    assert seen[0] == (0.25, 0.0) and seen[-1] == (2.0, 1.0) and {s for _, s in seen} == {0.0, 1.0}
    _feed(t, 8, vx_error=0.5)  # no promotion now, and the bound never falls: still on
    assert float(t.vel_err_scale[0]) == 1.0
    resumed = _tracker(vel_err_from_vx=1.0)
    resumed.load_state_dict({"vx_cmd_max": 1.25, "promotions": 4})
    assert float(resumed.vel_err_scale[0]) == 1.0
    resumed.load_state_dict({"vx_cmd_max": 0.75, "promotions": 2})
    assert float(resumed.vel_err_scale[0]) == 0.0
    assert float(_tracker().vel_err_scale[0]) == 1.0  # the field at 0: on from the start
    off = CurriculumTracker(CommandCurriculum(vel_err_from_vx=1.0), (0.0, 2.0), DT, 500, torch.zeros(1))
    assert off.vel_err_scale_now() == 1.0  # the curriculum off (as in every evaluation)


def test_env_reward_sees_the_vel_err_gate():
    """The gate reaches the captured step through its device array: while the bound is below vel_err_from_vx the
    reward lacks w_vel_err's share; once the tracker has set it the reward has it again."""
    from hopnewton.env.rewards import VEL_ERR

    curriculum = CommandCurriculum(enabled=True, start_vx=0.5, vel_err_from_vx=1.0)
    cfg = EnvConfig(num_envs=8, seed=3, curriculum=curriculum)
    cfg.randomization.enabled = False
    cfg.reward.w_vel_err = 2.0
    env = HopEnv(cfg)
    assert float(env.curriculum.vel_err_scale[0]) == 0.0
    weights = torch.tensor(list(cfg.reward.weights().values()))
    for bound in (0.5, 1.0):
        env.curriculum.load_state_dict({"vx_cmd_max": bound, "promotions": 0})
        _, reward, _, extras = env.step(torch.full((8, 4), 0.5))
        assert float(extras["log"]["Curriculum/vel_err_scale"]) == (0.0 if bound < 1.0 else 1.0)
        terms = torch.as_tensor(env.terms.numpy())
        w = weights.clone()
        w[VEL_ERR] *= 0.0 if bound < 1.0 else 1.0
        assert terms[:, VEL_ERR].abs().min() > 0.0  # the commands are off the speed: the cost is not 0
        torch.testing.assert_close(reward, terms @ w, rtol=1e-5, atol=1e-4)


def test_a_vel_err_gate_above_the_command_range_is_refused():
    with pytest.raises(ValueError, match="curriculum.vel_err_from_vx .* never reaches it"):
        EnvConfig(vx_cmd_range=(0.0, 2.0), curriculum=CommandCurriculum(enabled=True, vel_err_from_vx=2.5))
    EnvConfig(vx_cmd_range=(0.0, 2.0), curriculum=CommandCurriculum(enabled=True, vel_err_from_vx=2.0)).validate()
    with pytest.raises(ValueError, match="vel_err_from_vx"):  # negative, as every curriculum number
        EnvConfig(curriculum=CommandCurriculum(enabled=True, vel_err_from_vx=-1.0))


@pytest.mark.parametrize("bad", [{"waste_start_scale": 1.5}, {"waste_ramp_margin_vx": -0.1}, {"waste_ramp_steps": 0}])
def test_bad_energy_curriculum_config(bad):
    with pytest.raises(ValueError, match="curriculum.waste"):
        EnvConfig(curriculum=CommandCurriculum(**bad))


def test_env_reward_sees_the_waste_scale():
    """The step is a captured graph: the factor must reach the reward kernel through the device array."""
    from hopnewton.env.rewards import WASTE

    cfg = EnvConfig(num_envs=8, seed=3, curriculum=CommandCurriculum(enabled=True, waste_start_scale=0.0))
    cfg.randomization.enabled = False
    env = HopEnv(cfg)
    weights = torch.tensor(list(cfg.reward.weights().values()))
    for scale in (0.0, 0.5, 1.0):
        env.curriculum.waste_scale.fill_(scale)
        _, reward, _, _ = env.step(torch.full((8, 4), 0.5))
        terms = torch.as_tensor(env.terms.numpy())
        w = weights.clone()
        w[WASTE] *= scale
        assert terms[:, WASTE].abs().min() > 0.1  # half throttle wastes power
        torch.testing.assert_close(reward, terms @ w, rtol=1e-5, atol=1e-4)
