"""The committed models are what the README's command makes: each saved config equals its task's defaults."""

import json
from pathlib import Path

import pytest

import tasks
from hopnewton import REPO_ROOT
from hopnewton.apps.train import parse_args
from hopnewton.rl.train_args import build_configs
from hopnewton.util.config_tree import to_jsonable, with_current_names

MODELS = REPO_ROOT / "models"


def _model_dir(task: str) -> Path:
    d = MODELS / task
    if not d.is_dir():
        pytest.fail(f"models/{task}/ is missing: run python scripts/reproduce.py --update-repo on a GPU")
    return d


def _without_asset_path(env: dict) -> dict:
    """The asset is recorded relative to the project (older runs: an absolute path of the checkout that trained);
    compare its file name."""
    env = json.loads(json.dumps(env))
    env["sim"]["asset"] = Path(env["sim"]["asset"]).name
    return env


@pytest.mark.parametrize("task", tasks.TASKS)
def test_committed_model_config_equals_task_defaults(task):
    d = _model_dir(task)
    saved = json.loads((d / "config.json").read_text())
    record = json.loads((d / "record.json").read_text())
    # what `python scripts/train.py --task TASK` builds on the device the model was trained on
    env_cfg, ppo_cfg = build_configs(parse_args(["--task", task, "--device", record["device"]]))
    parts = record.get("parts") or [record]
    assert saved["task"] == task and saved.get("init_from") is None
    assert (saved["resume"] is None) == (len(parts) == 1)  # a continuation is only ever of the same training
    assert saved["max_iterations"] == tasks.budget(task).max_iterations
    # a field renamed since (w_eff -> w_waste) under its new name, one added since (EnvConfig.ADDED_FIELDS) at the
    # value that trained then: once a default differs from that, the committed models must be retrained
    saved_env = with_current_names(env_cfg, saved["env"])
    assert _without_asset_path(saved_env) == _without_asset_path(to_jsonable(env_cfg))
    saved_ppo = dict(saved["ppo"])
    # runs resumed before train.py gave rsl-rl's probe runner a copy recorded the key it adds (None: one GPU)
    assert saved_ppo.pop("multi_gpu", None) is None
    # the run folder's name (--run-name, a call option like --log-root) is not part of the recipe
    saved_ppo["run_name"] = to_jsonable(ppo_cfg)["run_name"]
    assert saved_ppo == to_jsonable(ppo_cfg)
    assert record["command"].split()[:4] == ["python", "scripts/train.py", "--task", task]
    # nothing that changes what is trained: no override, budget, size, seed or preset; the training may go on over
    # several calls, each the first command plus --resume of the previous call's last checkpoint
    changing = ("--resume", "--max-iterations", "--num-envs", "--seed", "--ppo-preset", "--reward-preset")
    assert not [a for a in record["command"].split()[4:] if "=" in a or a in changing]
    assert parts[0]["command"] == record["command"]
    for earlier, later in zip(parts[:-1], parts[1:], strict=True):
        assert _without_call_options(later["command"]) == _without_call_options(record["command"])
        # an earlier call ended at its time limit, or was ended by its host after its last checkpoint
        assert "--resume" in later["command"].split() and (earlier["stopped_by_time_limit"] or earlier.get("killed"))
        assert later["start_iteration"] == earlier["start_iteration"] + earlier["iterations"]
    # the whole budget ran (a --time-limit-s guard may end a call, but not the training)
    assert record["iterations"] == saved["max_iterations"] == sum(p["iterations"] for p in parts)
    assert not record.get("stopped_by_time_limit", False)


def _without_call_options(command: str) -> list[str]:
    """A training call's command without what may differ between the calls of one training: where it logs, its
    time guard, and the checkpoint it continues."""
    words, out = command.split(), []
    skip = {"--resume", "--time-limit-s", "--log-root", "--run-name"}
    i = 0
    while i < len(words):
        if words[i] in skip:
            i += 2
            continue
        out.append(words[i])
        i += 1
    return out


@pytest.mark.parametrize("task", tasks.TASKS)
def test_committed_model_has_one_checkpoint_and_its_export(task):
    d = _model_dir(task)
    record = json.loads((d / "record.json").read_text())
    steps_per_env = json.loads((d / "config.json").read_text())["ppo"]["num_steps_per_env"]
    (ckpt,) = d.glob("model_*.pt")
    assert int(ckpt.stem.split("_")[1]) == record["iterations"] - 1  # rsl-rl numbers iterations from 0
    assert record["env_steps"] == record["iterations"] * record["num_envs"] * steps_per_env
    for name in ("policy.pt", "policy.onnx", "metadata.json"):
        assert (d / "exported" / name).is_file(), name
    for key in ("seed", "commit", "device_name", "wall_clock_s", "versions"):
        assert record[key] not in (None, "", "unknown"), key
