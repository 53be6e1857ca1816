"""``tasks.load(name, overrides)``: the one way training, evaluation and reproduce get a task's configs (the task's
defaults, or a given pair, then a run's saved config, then the ``key=value`` overrides), and its one-line errors."""

import importlib
import json

import pytest

import tasks
from hopnewton import MODELS_DIR
from hopnewton.util import config_tree
from hopnewton.util.config_tree import OverrideError, to_jsonable


@pytest.mark.parametrize("name", tasks.TASKS)
def test_load_without_overrides_is_what_the_task_module_builds(name):
    module = importlib.import_module(f"tasks.{name}")
    env_cfg, ppo_cfg = tasks.load(name)
    assert to_jsonable(env_cfg) == to_jsonable(module.env_config())
    assert ppo_cfg == module.ppo_config()
    assert tasks.load(name) == tasks.default_config(name)


def test_overrides_apply_in_order_to_fresh_configs():
    env_cfg, ppo_cfg = tasks.load(
        "hop_forward",
        [
            "env.reward.w_waste=0.5",
            "ppo.algorithm.learning_rate=3e-4",
            "env.vx_cmd_range=(0.5,1.5)",
            "env.reward.w_waste=0.25",
        ],
    )
    assert env_cfg.reward.w_waste == 0.25  # the later of two overrides of one key
    assert env_cfg.vx_cmd_range == (0.5, 1.5) and ppo_cfg["algorithm"]["learning_rate"] == 3e-4
    default_env, default_ppo = tasks.load("hop_forward")
    assert default_env.reward.w_waste == 1.0 and default_ppo["algorithm"]["learning_rate"] == 1.0e-3


def test_overrides_go_over_a_given_config():
    """A trainer's settings (``config``) come first, the overrides after them (what train.py's build_configs does)."""
    env_cfg, ppo_cfg = tasks.default_config("hop_in_place")
    env_cfg.num_envs, env_cfg.seed = 8, 5
    ppo_cfg["run_name"] = "x"
    got_env, got_ppo = tasks.load("hop_in_place", ["env.seed=3", "ppo.run_name=y"], config=(env_cfg, ppo_cfg))
    assert (got_env.num_envs, got_env.seed, got_ppo["run_name"]) == (8, 3, "y")


def test_a_saved_config_is_read_over_the_defaults():
    """A run's config.json: its env section over the task's defaults, its PPO dict in place of the task's; an empty or
    missing section keeps the defaults; the overrides come last."""
    saved = {"task": "hop_forward", "env": {"num_envs": 8, "reward": {"w_waste": 0.7}}, "ppo": {"num_steps_per_env": 5}}
    env_cfg, ppo_cfg = tasks.load("hop_forward", ["env.seed=2"], saved=saved)
    default_env, default_ppo = tasks.load("hop_forward")
    assert (env_cfg.num_envs, env_cfg.reward.w_waste, env_cfg.seed) == (8, 0.7, 2)
    assert env_cfg.reward.sigma_v == default_env.reward.sigma_v == 0.35  # not in the saved section: the task's
    assert ppo_cfg == {"num_steps_per_env": 5}
    assert tasks.load("hop_forward", saved={"env": None, "ppo": {}}) == (default_env, default_ppo)
    assert tasks.load("hop_forward", saved={}) == (default_env, default_ppo)


def test_a_committed_config_with_the_old_waste_name_loads_with_one_note(monkeypatch, capsys):
    """models/reference/hop_forward_two_stage/config.json names the waste weight w_eff (its runs predate the
    rename): it loads under w_waste, and the note is printed once however often it is read."""
    monkeypatch.setattr(config_tree, "_NOTED", set())
    saved = json.loads((MODELS_DIR / "reference" / "hop_forward_two_stage" / "config.json").read_text())
    assert "w_eff" in saved["env"]["reward"] and "w_waste" not in saved["env"]["reward"]
    env_cfg, _ = tasks.load("hop_forward", saved=saved)
    assert env_cfg.reward.w_waste == saved["env"]["reward"]["w_eff"] == 0.3
    tasks.load("hop_forward", saved=saved)
    config_tree.with_current_names(env_cfg, saved["env"])  # resume's comparison reads it too
    err = capsys.readouterr().err
    note = "note: saved config field RewardConfig.w_eff is now RewardConfig.w_waste; loaded under the new name\n"
    assert err == note


@pytest.mark.parametrize(
    ("call", "error", "message"),
    [
        (lambda: tasks.load("nope"), tasks.UnknownTaskError, "unknown task 'nope'; available tasks: hop_forward"),
        (
            lambda: tasks.load("nope", config=tasks.default_config("hop_forward")),
            tasks.UnknownTaskError,
            "unknown task 'nope'",
        ),
        (lambda: tasks.load("hop_forward", ["env.reward.w_wast=1"]), OverrideError, "'w_wast' is not one of"),
        (lambda: tasks.load("hop_forward", ["env.reward.w_eff=1"]), OverrideError, "'w_eff' is now called 'w_waste'"),
        (lambda: tasks.load("hop_forward", ["env.seed"]), OverrideError, "expected key=value"),
        (lambda: tasks.load("hop_forward", "env.seed=1"), OverrideError, "a list of key=value strings"),
    ],
)
def test_bad_input_is_one_clear_error(call, error, message):
    with pytest.raises(error, match=message) as info:
        call()
    assert "\n" not in str(info.value)
