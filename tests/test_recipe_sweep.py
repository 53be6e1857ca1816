"""The candidate recipes of docs/runs/recipe_sweep/ (sweep s2 and the earlier v1-v4) stay drop-in replacements of
tasks/hop_forward.py: each builds a valid config under today's code and leaves the ablations and PPO config alone."""

import importlib.util
import json
from pathlib import Path

import pytest

from hopnewton import REPO_ROOT
from hopnewton.util.config_tree import to_jsonable
from tasks import hop_forward

SWEEP = REPO_ROOT / "docs" / "runs" / "recipe_sweep"
CANDIDATES = sorted((SWEEP / "s2" / "candidates").glob("r*.py")) + sorted((SWEEP / "s3" / "candidates").glob("r*.py"))
EARLIER = sorted((SWEEP / "candidates").glob("v*_hop_forward.py"))
NEXT = sorted((SWEEP / "s4" / "candidates").glob("r*.py"))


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


def _changed(cfg, base) -> dict:
    a, b = _flat(to_jsonable(cfg)), _flat(to_jsonable(base))
    return {k: v for k, v in a.items() if v != b.get(k, object())}


def _check_candidate(sweep_dir: str, name: str, change: dict, base):
    """``sweep_dir``'s candidate ``name`` is a drop-in task file: a valid config that differs from ``base`` (an
    EnvConfig) in ``change`` only, today's budget, PPO config and ablation base, listed in the spec with seeds 0 and 1.
    Returns the spec."""
    from hopnewton.tools.sweep import load_sweep

    c = _load(SWEEP / sweep_dir / "candidates" / f"{name}.py")
    cfg = c.env_config()
    cfg.validate()
    assert _changed(cfg, base) == change
    assert c.budget() == hop_forward.budget() and c.ppo_config() == hop_forward.ppo_config()
    assert to_jsonable(c.ablation_base()) == to_jsonable(hop_forward.ablation_base())
    sweep = load_sweep(SWEEP / sweep_dir / "sweep.toml")
    assert {(x.name, x.seed) for x in sweep.candidates if x.group == name} == {(f"{name}_s0", 0), (f"{name}_s1", 1)}
    return sweep


def test_the_sweep_spec_names_every_candidate():
    from hopnewton.tools.sweep import load_sweep

    files = set()
    for name in ("s2", "s3"):
        sweep = load_sweep(SWEEP / name / "sweep.toml")
        assert sweep.task == "hop_forward"
        files |= {c.task_file for c in sweep.candidates}
    assert sorted(files) == sorted(p.resolve() for p in CANDIDATES)


@pytest.mark.parametrize("path", CANDIDATES + EARLIER + NEXT, ids=lambda p: p.stem)
def test_candidate_is_a_drop_in_hop_forward(path):
    """Each candidate builds a valid config, and swapping it in leaves the ablations and the PPO config alone."""
    c = _load(path)
    cfg = c.env_config()
    cfg.validate()  # fields assigned after construction, checked as HopEnv will
    # the ablations take their one change from ablation_base(): swapping the file must not change them
    assert to_jsonable(c.ablation_base()) == to_jsonable(hop_forward.ablation_base())
    assert c.ppo_config() == hop_forward.ppo_config()
    # every candidate changes only the reward shape, the curriculum and the contact randomization
    allowed = ("curriculum.", "reward.sigma_v", "reward.w_waste", "reward.waste_by_tracking")
    allowed += ("randomization.contact_dampratio",)
    changed = _changed(cfg, hop_forward.ablation_base())
    assert changed and all(k.startswith(allowed) for k in changed), changed
    budget = c.budget()
    assert budget.cuda_num_envs == 4096
    assert (budget.cpu_init_from, budget.cpu_max_iterations) == ("hop_in_place", 800)


@pytest.mark.parametrize("path", CANDIDATES, ids=lambda p: p.stem)
def test_s2_and_s3_candidates_train_on_the_fixed_contact(path):
    """Sweeps s2 and s3 run on the 4 ms contact, which adds no energy down to 0.2 (docs/MODEL.md §4): no floor."""
    c = _load(path)
    assert "randomization.contact_dampratio" not in _changed(c.env_config(), hop_forward.ablation_base())
    assert c.budget().max_iterations == 600


@pytest.mark.parametrize(
    ("name", "source"),
    [("r3_1200", "s2/candidates/r3_curfast.py"), ("r4_1200", "s2/candidates/r4_curfast_w1.py"),
     ("r6_1200", "s3/candidates/r6_w1_gated.py")],
)  # fmt: skip
def test_s4_candidates_are_their_sources_with_a_1200_iteration_budget(name, source):
    import dataclasses

    from hopnewton.tools.sweep import load_sweep

    assert {c.name for c in load_sweep(SWEEP / "s4" / "sweep.toml").candidates} == {p.stem for p in NEXT}
    c, src = _load(SWEEP / "s4" / "candidates" / f"{name}.py"), _load(SWEEP / source)
    assert to_jsonable(c.env_config()) == to_jsonable(src.env_config())
    assert c.budget() == dataclasses.replace(src.budget(), max_iterations=1200)


def test_the_default_is_r4_with_a_1200_iteration_budget_promoted_within_0_2_and_the_stride_term():
    """r4_curfast_w1 met 14 of 15 grid cells at 1,185 iterations (docs/runs/recipe_sweep/s2/README.md), the most of
    any candidate: tasks/hop_forward.py is s4's r4_1200, that recipe trained from scratch for 1,200 iterations, with
    s6's one change (the curriculum promotes within 0.2 m/s, not 0.1) and s10's (2 of the tracking weight of 3 moved
    to the stride-averaged term)."""
    chosen = _load(SWEEP / "s4" / "candidates" / "r4_1200.py")
    default = hop_forward.env_config()
    assert _changed(default, chosen.env_config()) == {"curriculum.max_vx_bias": 0.2} | S10["r14_stride_mix"]
    assert chosen.budget() == hop_forward.budget()


def test_aot_cache_compiles_an_env_module_for_the_gpu_on_this_cpu(tmp_path):
    """aot_cache.py's mechanism: one of the env's Warp modules compiles ahead of time for sm_90 (cubin and
    PTX) without a GPU, and the script rejects an architecture that is not a compute capability."""
    import warp as wp

    import hopnewton.physics.motor

    aot = _load(REPO_ROOT / "docs" / "runs" / "recipe_sweep" / "aot_cache.py")
    module = wp.get_module(hopnewton.physics.motor.__name__)
    for use_ptx in (False, True):
        wp.compile_aot_module(module, arch=90, module_dir=tmp_path, use_ptx=use_ptx)
    assert list(tmp_path.rglob("*.sm90.cubin")) and list(tmp_path.rglob("*.sm90.ptx"))
    with pytest.raises(SystemExit):
        aot.parse_args(["--arch", "3"])
    assert aot.parse_args([]).arch == 90


def test_s5_overrides_apply_to_the_default():
    """Sweep s5's candidates are override sets on today's tasks/hop_forward.py; each builds a config that differs from
    the task's only in the PPO update counts it names."""
    from hopnewton.apps.train import parse_args
    from hopnewton.rl.train_args import build_configs
    from hopnewton.tools.sweep import load_sweep

    sweep = load_sweep(SWEEP / "s5" / "sweep.toml")
    assert sweep.task == "hop_forward" and all(c.task_file is None for c in sweep.candidates)
    base_env, base_ppo = build_configs(parse_args(["--task", "hop_forward", "--device", "cpu"]))
    for c in sweep.candidates:
        env, ppo = build_configs(parse_args(["--task", "hop_forward", "--device", "cpu", *c.overrides]))
        assert to_jsonable(env) == to_jsonable(base_env)
        changed = {k for k, v in _flat(ppo).items() if v != _flat(base_ppo)[k]}
        assert changed == {k.split("=")[0].removeprefix("ppo.") for k in c.overrides}, c.name


@pytest.mark.parametrize(
    ("name", "change"), [("r8_vel6", {"reward.w_vel_track": 6.0}), ("r10_bias02", {"curriculum.max_vx_bias": 0.2})]
)
def test_s6_candidates_are_the_default_with_one_change(name, change):
    """s6 (docs/runs/recipe_sweep/s6/) tests two ways of making the default track at speed: each is a drop-in task
    file with one field changed and the default's budget, listed in the spec with two seeds."""
    base = _s6_winner().env_config()
    base.curriculum.max_vx_bias = 0.1  # the default that s6 ran against (s4's r4_1200)
    assert _check_candidate("s6", name, change, base).seeds == (0, 1)


def _s6_winner():
    """s6's r10_bias02: the default from s6 until s10 (the one s8, s9 and s10 ran against)."""
    return _load(SWEEP / "s6" / "candidates" / "r10_bias02.py")


def test_s6_winner_is_the_default_before_s10():
    """s6's r10_bias02 won (docs/runs/recipe_sweep/s6/README.md) and was tasks/hop_forward.py until s10's r14, which
    changed nothing but the split of the tracking weight."""
    c = _s6_winner()
    assert _changed(hop_forward.env_config(), c.env_config()) == S10["r14_stride_mix"]
    assert c.budget() == hop_forward.budget() and c.ppo_config() == hop_forward.ppo_config()


def test_s10_winner_is_the_default():
    """s10's r14_stride_mix won on the GPU (docs/runs/recipe_sweep/s10/README.md) and became tasks/hop_forward.py: the
    committed model is its seed 0 (tests/test_models.py checks the config)."""
    c = _load(SWEEP / "s10" / "candidates" / "r14_stride_mix.py")
    assert to_jsonable(c.env_config()) == to_jsonable(hop_forward.env_config())
    assert c.budget() == hop_forward.budget() and c.ppo_config() == hop_forward.ppo_config()


@pytest.mark.parametrize(
    ("sweep_dir", "name", "change"),
    [("s8", "r11_vel6", {"reward.w_vel_track": 6.0}), ("s9", "r12_waste15", {"reward.w_waste": 1.5})],
)
def test_s8_s9_candidates_are_the_default_with_one_change(sweep_dir, name, change):
    """s8 doubles the tracking weight of the default of their day (s6's winner), s9 raises its waste weight
    (docs/runs/recipe_sweep/s8/, s9/): each a drop-in task file with one field changed and the default's budget, with
    two seeds."""
    sweep = _check_candidate(sweep_dir, name, change, _s6_winner().env_config())
    assert {(x.name, x.seed) for x in sweep.candidates} == {(f"{name}_s0", 0), (f"{name}_s1", 1)}


S10 = {
    "r14_stride_mix": {"reward.w_vel_track": 1.0, "reward.w_vel_stride": 2.0},
    "r15_stride": {"reward.w_vel_track": 0.0, "reward.w_vel_stride": 3.0},
    "r16_energy": {"curriculum.waste_start_scale": 0.5, "curriculum.waste_ramp_margin_vx": 0.5},
}
S10["r17_stride_energy"] = S10["r14_stride_mix"] | S10["r16_energy"]
S10["r18_z30"] = {"z_tgt_range": [0.3, 0.65]}  # trains below the grid's 0.35-m row; evaluation keeps 0.35-0.65


@pytest.mark.parametrize(("name", "change"), S10.items(), ids=list(S10))
def test_s10_candidates_are_the_default_with_their_ideas(name, change):
    """s10 tries the stride-averaged tracking term (two splits of the tracking weight), the energy curriculum, (r17)
    both, and (r18) apex targets from 0.30 m on the default of their day, s6's winner (docs/runs/recipe_sweep/s10/):
    each a drop-in task file with only those changes, the default's budget, two seeds."""
    _check_candidate("s10", name, change, _s6_winner().env_config())


def test_s13_is_the_default_with_two_more_seeds_and_the_energy_curriculum():
    """s13 (docs/runs/recipe_sweep/s13/, run on one H100): today's default with seeds 2 and 3, and s10's r17 (the
    stride split with the energy curriculum) as overrides of today's default, which is r14."""
    import tasks
    from hopnewton.tools.sweep import load_sweep

    sweep = load_sweep(SWEEP / "s13" / "sweep.toml")
    assert {(x.name, x.seed) for x in sweep.candidates} == {
        ("default_s2", 2),
        ("default_s3", 3),
        ("e17_energy_s2", 2),
        ("e17_energy_s3", 3),
    }
    default = next(x for x in sweep.candidates if x.group == "default")
    assert default.task_file == SWEEP / "s10" / "candidates" / "r14_stride_mix.py" and not default.overrides
    energy = next(x for x in sweep.candidates if x.group == "e17_energy")
    cfg, _ = tasks.load("hop_forward", energy.overrides)
    r17 = _load(SWEEP / "s10" / "candidates" / "r17_stride_energy.py").env_config()
    assert to_jsonable(cfg) == to_jsonable(r17)


@pytest.mark.parametrize("spec", ["warm.toml", "warm_s1.toml", "warm_s2.toml"])
def test_s14_warm_check_changes_one_reward_field_from_two_gpu_policies(spec):
    """s14's CPU pre-check (docs/runs/recipe_sweep/s14/): s10's warm instrument (fixed learning rate 1e-4, the bound at
    2 m/s) on r14's file, from the committed policy or s13's e17 seed 2, each candidate its control plus at most one
    reward field; warm_s1.toml and warm_s2.toml are seeds 1 and 2 of the same."""
    import tasks
    from hopnewton.tools.sweep import load_sweep

    sweep = load_sweep(SWEEP / "s14" / spec)
    instrument = ["env.curriculum.start_vx=2.0", "ppo.algorithm.learning_rate=1e-4", "ppo.algorithm.schedule=fixed"]
    starts = {}
    for c in sweep.candidates:
        assert c.task_file == SWEEP / "s10" / "candidates" / "r14_stride_mix.py"
        init = [o for o in c.overrides if o.startswith("--init-from=")]
        assert len(init) == 1 and c.overrides[1:4] == instrument
        starts.setdefault(init[0], []).append(c)
        extra = [o for o in c.overrides if o not in init + instrument]
        assert len(extra) <= 1 and all(o.startswith("env.reward.") for o in extra)
        tasks.load("hop_forward", extra)  # the override names a real field
    assert sorted(starts) == ["--init-from=/tmp/e17_s2.pt", "--init-from=/tmp/r14_s0.pt"]
    assert all(any(len(c.overrides) == 4 for c in group) for group in starts.values())  # each start has its control


S15 = {"r19_velerr": {"reward.w_vel_err": 2.0}}
S15["r20_energy_velerr"] = S15["r19_velerr"] | S10["r16_energy"]


def test_s14_weight_check_is_k4_at_other_weights():
    """s14/weight.toml: k4 (the linear cost from e17's seed 2) with w_vel_err 1 and 4 instead of 2, two seeds."""
    from hopnewton.tools.sweep import load_sweep

    k4 = next(c for c in load_sweep(SWEEP / "s14" / "warm.toml").candidates if c.name == "k4_e17_velerr")
    runs = load_sweep(SWEEP / "s14" / "weight.toml").candidates
    assert {(c.name, c.seed) for c in runs} == {
        (f"{n}_s{k}", k) for n in ("k5_e17_velerr1", "k6_e17_velerr4") for k in (0, 1)
    }
    for c in runs:
        weight = "1.0" if c.group == "k5_e17_velerr1" else "4.0"
        assert c.task_file == k4.task_file
        assert c.overrides == [o.replace("w_vel_err=2.0", f"w_vel_err={weight}") for o in k4.overrides]


def test_s15_gpu_continuation_is_s14s_pair_from_e17():
    """s15/finetune.toml runs s14's k3 and k4 (the control and the linear cost from e17's seed 2) on the GPU: the same
    overrides on the same task file."""
    from hopnewton.tools.sweep import load_sweep

    ft = {c.name: c for c in load_sweep(SWEEP / "s15" / "finetune.toml").candidates}
    warm = {c.name: c for c in load_sweep(SWEEP / "s14" / "warm.toml").candidates}
    assert sorted(ft) == ["g0_e17", "g1_e17_velerr"]
    for g, k in [("g0_e17", "k3_e17"), ("g1_e17_velerr", "k4_e17_velerr")]:
        assert (ft[g].task_file, ft[g].overrides) == (warm[k].task_file, warm[k].overrides)


@pytest.mark.parametrize(("name", "change"), S15.items(), ids=list(S15))
def test_s15_candidates_are_todays_default_with_the_linear_speed_cost(name, change):
    """s15 (docs/runs/recipe_sweep/s15/, prepared for the GPU) adds the linear speed-error cost that s14's warm checks
    favoured to today's default (r14), alone and with the energy curriculum: drop-in task files, two seeds."""
    _check_candidate("s15", name, change, hop_forward.env_config())


S16 = {"r21_velerr_gated": S15["r19_velerr"] | {"curriculum.vel_err_from_vx": 1.0}}
S16["r22_energy_velerr_gated"] = S16["r21_velerr_gated"] | S10["r16_energy"]


@pytest.mark.parametrize(("name", "change"), S16.items(), ids=list(S16))
def test_s16_candidates_hold_the_linear_speed_cost_until_the_bound_rises(name, change):
    """s16 (docs/runs/recipe_sweep/s16/, prepared for the GPU) is s15's pair with the linear speed-error cost held off
    until the command bound reaches 1.0 m/s (s15's r19 and r20, with it from the start, fell or flew from scratch):
    drop-in task files, two seeds."""
    _check_candidate("s16", name, change, hop_forward.env_config())


def test_s17_candidate_is_r21_on_a_quarter_of_the_envs_for_twice_the_iterations():
    """s17 (docs/runs/recipe_sweep/s17/, prepared for the GPU) trains s16's r21 reward and curriculum unchanged, on
    1024 GPU envs for 2,400 iterations (r21: 4096 for 1,200); the CPU budget, the PPO config and the ablations stay."""
    import dataclasses

    from hopnewton.tools.sweep import load_sweep

    r21 = _load(SWEEP / "s16" / "candidates" / "r21_velerr_gated.py")
    c = _load(SWEEP / "s17" / "candidates" / "r23_velerr_1024envs.py")
    cfg = c.env_config()
    cfg.validate()
    assert _changed(cfg, r21.env_config()) == {}
    assert c.budget() == dataclasses.replace(hop_forward.budget(), max_iterations=2400, cuda_num_envs=1024)
    assert c.ppo_config() == hop_forward.ppo_config()
    assert to_jsonable(c.ablation_base()) == to_jsonable(hop_forward.ablation_base())
    sweep = load_sweep(SWEEP / "s17" / "sweep.toml")
    seeds = {("r23_velerr_1024envs_s0", 0), ("r23_velerr_1024envs_s1", 1)}
    assert {(x.name, x.seed) for x in sweep.candidates} == seeds


def test_s17_checkpoint_spread_tabulates_each_checkpoint_and_the_spread(tmp_path, capsys):
    """checkpoint_spread.py: a run folder stands for its last K checkpoints by iteration (not by name); each row reads
    that checkpoint's grid and headline metrics (as the sweep's ranking reads them, sweep.evaluation_summary); the
    summary line gives the mean, least and most cells."""
    script = _load(SWEEP / "s17" / "checkpoint_spread.py")
    run = tmp_path / "run"
    run.mkdir()
    for it in (900, 1000, 1100, 1199):
        (run / f"model_{it}.pt").write_bytes(b"")
    out = tmp_path / "spread"
    for it, cells, falls, watts in ((1000, 9, 2, 2.5), (1100, 14, 0, 2.0), (1199, 4, 1, 3.0)):
        d = out / f"run_{it}"
        (d / "eval_grid").mkdir(parents=True)
        (d / "eval_headline").mkdir()
        grid_cells = [{"falls": falls, "mean_power_w": 2.0}, {"falls": 0, "mean_power_w": 3.0}]
        grid = {"grid_cells_met": cells, "grid_summary": {"cells": grid_cells}}
        (d / "eval_grid" / "metrics.json").write_text(json.dumps(grid))
        head = {"summary": {"mean_power_w": {"mean": watts}, "vx_mean": {"mean": 1.4}}, "falls": {"per_env": [0, 0]}}
        (d / "eval_headline" / "metrics.json").write_text(json.dumps(head))
    assert script.main([str(run), "--last", "3", "--out", str(out), "--no-eval"]) == 0
    text = capsys.readouterr().out
    assert [r["iteration"] for r in json.loads((out / "spread.json").read_text())] == [1000, 1100, 1199]
    assert "| run | 1100 | 14 of 15 | 0 | 2.00 | 1.40 |" in text
    assert "3 checkpoints: grid cells mean 9.0, least 4, most 14; headline power mean 2.50 W" in text
    assert (out / "spread.md").read_text() == text
    with pytest.raises(SystemExit):  # model_900 has no evaluation
        script.main([str(run), "--last", "4", "--out", str(out), "--no-eval"])
    with pytest.raises(SystemExit):
        script.main([str(tmp_path / "missing.pt"), "--out", str(out), "--no-eval"])


def test_s15_episode_terms_weighs_the_episode_sums_per_step(tmp_path, capsys):
    """episode_terms.py (s15's falling-mode numbers): each term's episode sum times its weight from config.json, over
    the episode's steps (the alive sum), at the logged step nearest each asked iteration."""
    from torch.utils.tensorboard import SummaryWriter

    from hopnewton.env.rewards import TERM_NAMES

    script = _load(SWEEP / "s15" / "episode_terms.py")
    writer = SummaryWriter(str(tmp_path / "tb"))
    for step, steps in ((10, 20.0), (20, 40.0)):
        for name in TERM_NAMES:
            writer.add_scalar(f"Episode_Term/{name}", {"alive": steps, "manifold": 0.5 * steps}.get(name, 0.0), step)
        writer.add_scalar("Episode_Term/vel_err", -0.1 * steps, step)
        writer.add_scalar("Termination/tilt", 1.0, step)
        writer.add_scalar("Policy/mean_std", 0.3, step)
    writer.close()
    events = next((tmp_path / "tb").glob("events*"))
    config = tmp_path / "config.json"
    config.write_text(json.dumps({"env": {"reward": {"w_manifold": 6.0, "w_vel_err": 2.0, "w_alive": 0.0}}}))
    assert script.main([str(events), str(config), "--iterations", "9", "19"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [line.split(":")[0] for line in lines] == ["iteration 10", "iteration 20"]
    for line, steps in zip(lines, ("20.0", "40.0"), strict=True):
        # 6 x 0.5 per step from the manifold, 2 x -0.1 from the linear cost; the zero weights are not listed
        assert f"{steps} steps per episode" in line and "+2.80 (manifold +3.00, vel_err -0.20)" in line
    with pytest.raises(SystemExit):
        script.main([str(tmp_path / "missing"), str(config)])


def test_s16_same_until_gate_finds_the_first_differing_iteration(tmp_path, capsys):
    script = _load(SWEEP / "s16" / "same_until_gate.py")
    head = "iteration,wall_s,mean_reward,vx_cmd_max\n"
    a = head + "1,0.1,5.0,0.5\n2,0.2,6.0,0.52\n3,0.3,7.0,1.0\n4,0.4,8.0,1.0\n"
    b = head + "1,0.9,5.0,0.5\n2,0.8,6.0,0.52\n3,0.7,7.0,1.0\n4,0.6,8.5,1.0\n"  # other wall clock, apart from 4
    (tmp_path / "a.csv").write_text(a)
    (tmp_path / "b.csv").write_text(b)
    assert script.main([str(tmp_path / "a.csv"), str(tmp_path / "b.csv")]) == 0
    out = capsys.readouterr().out
    assert "first differing iteration: 4" in out and out.count("first above 0.5 m/s at iteration 2") == 2
    (tmp_path / "empty.csv").write_text("")
    with pytest.raises(SystemExit):
        script.main([str(tmp_path / "a.csv"), str(tmp_path / "empty.csv")])
