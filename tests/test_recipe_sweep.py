"""The candidate recipes of docs/runs/recipe_sweep/ stay drop-in replacements of tasks/hop_forward.py: each builds a
valid config under today's code, differs from the task only where its docstring says, and leaves the ablations alone."""

import importlib.util
from pathlib import Path

import pytest

from hopnewton import REPO_ROOT
from hopnewton.config import to_jsonable
from tasks import hop_forward

CANDIDATES = sorted((REPO_ROOT / "docs" / "runs" / "recipe_sweep" / "candidates").glob("v*_hop_forward.py"))


def _load(path: Path):
    spec = importlib.util.spec_from_file_location(f"candidate_{path.stem}", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _flat(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def test_there_are_four_candidates():
    assert [p.name for p in CANDIDATES] == [f"v{k}_hop_forward.py" for k in range(1, 5)]


@pytest.mark.parametrize("path", CANDIDATES, ids=lambda p: p.stem)
def test_candidate_is_a_drop_in_hop_forward(path):
    c = _load(path)
    cfg = c.env_config()
    cfg.validate()  # fields assigned after construction, checked as HopEnv will
    # the ablations take their one change from ablation_base(): swapping the file must not change them
    assert to_jsonable(c.ablation_base()) == to_jsonable(hop_forward.ablation_base())
    assert c.ppo_config() == hop_forward.ppo_config()
    changed = {
        k: v
        for k, v in _flat(to_jsonable(cfg)).items()
        if v != _flat(to_jsonable(hop_forward.env_config())).get(k, object())
    }
    allowed = {"curriculum.enabled", "randomization.contact_dampratio", "reward.sigma_v", "reward.w_waste"}
    assert changed and set(changed) <= allowed, changed
    assert changed["curriculum.enabled"] is True
    assert changed["randomization.contact_dampratio"] == [0.36, 1.0]
    budget = c.budget()
    assert budget.max_iterations == 600 and budget.cuda_num_envs == 4096
    assert (budget.cpu_init_from, budget.cpu_max_iterations) == ("hop_in_place", 800)


def test_candidates_cross_sigma_v_with_w_waste():
    grid = {(c.env_config().reward.sigma_v, c.env_config().reward.w_waste) for c in map(_load, CANDIDATES)}
    assert grid == {(0.25, 0.3), (0.35, 0.3), (0.25, 0.5), (0.35, 0.5)}


def test_aot_cache_compiles_an_env_module_for_the_gpu_on_this_cpu(tmp_path):
    """aot_cache.py's mechanism: one of the env's Warp modules compiles ahead of time for sm_90 (cubin and
    PTX) without a GPU, and the script rejects an architecture that is not a compute capability."""
    import warp as wp

    import hopnewton.motor

    aot = _load(REPO_ROOT / "docs" / "runs" / "recipe_sweep" / "aot_cache.py")
    module = wp.get_module(hopnewton.motor.__name__)
    for use_ptx in (False, True):
        wp.compile_aot_module(module, arch=90, module_dir=tmp_path, use_ptx=use_ptx)
    assert list(tmp_path.rglob("*.sm90.cubin")) and list(tmp_path.rglob("*.sm90.ptx"))
    with pytest.raises(SystemExit):
        aot.parse_args(["--arch", "3"])
    assert aot.parse_args([]).arch == 90
