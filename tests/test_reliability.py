"""Bad input and hostile runs (issue 15): one line, a non-zero exit status, nothing written, checked before any work;
committed results change only when asked. Each case is a row of docs/RELIABILITY.md."""

import hashlib
import json
import math
import shutil
from pathlib import Path

import pytest

from hopnewton import DEFAULT_ASSET, REPO_ROOT
from hopnewton.apps import evaluate as ev
from hopnewton.apps import export_policy as xp
from hopnewton.apps import export_usd as xu
from hopnewton.tools import benchmark as bench
from hopnewton.tools import fuzz
from hopnewton.tools import sensitivity as sens

DOCS = REPO_ROOT / "docs"
MODEL = REPO_ROOT / "models" / "hop_forward"
(CKPT,) = MODEL.glob("model_*.pt")  # the committed checkpoint (tests/test_models.py: exactly one)


def _digest(root: Path) -> str:
    h = hashlib.sha256()
    for path in sorted(p for p in root.rglob("*") if p.is_file()):
        h.update(str(path.relative_to(root)).encode())
        h.update(path.read_bytes())
    return h.hexdigest()


@pytest.fixture(scope="module", autouse=True)
def docs_unchanged():
    """Every test below, the refused ones aimed at docs/ included, leaves the committed docs byte for byte."""
    before = _digest(DOCS)
    yield
    assert _digest(DOCS) == before, "a test changed the committed docs/"


def _refused(main, argv, capsys, expected: str, code: int = 2) -> None:
    assert main([str(a) for a in argv]) == code
    err = [line for line in capsys.readouterr().err.splitlines() if not line.startswith("Warp CUDA warning")]
    assert len(err) == 1 and err[0].startswith("error: ") and expected in err[0], err


@pytest.fixture
def a_file(tmp_path) -> Path:
    """A plain file, so that any path below it cannot be created (os.access cannot tell when tests run as root)."""
    path = tmp_path / "a_file"
    path.write_text("x")
    return path


# ------------------------------------------------------------------ committed results change only when asked


def test_default_outputs_are_outside_docs():
    out = REPO_ROOT / "out"
    defaults = {
        "benchmark": bench.parse_args(["--device", "cpu"]).out_dir,
        "sensitivity --json": sens.parse_args([]).json,
        "sensitivity --fig-dir": sens.parse_args([]).fig_dir,
        "evaluate --out": ev.parse_args(["--policy", "hover"]).out,
    }
    for name, path in defaults.items():
        assert path.is_relative_to(out), f"{name} defaults to {path}, not under out/"
        assert not path.exists(), f"{name} defaults to an existing {path}: a second run would be refused"
    assert bench.parse_args(["--device", "cpu", "--quick"]).out_dir.parent == out / "benchmarks" / "cpu"
    # two default evaluations never share a folder
    first = ev.parse_args(["--policy", "hover"]).out
    made = [p for p in (first.parent.parent, first.parent) if not p.exists()]
    first.mkdir(parents=True)
    try:
        assert ev.parse_args(["--policy", "hover"]).out != first
    finally:
        for p in (first, *reversed(made)):
            p.rmdir()
    from hopnewton.rl.export import default_out_dir

    assert default_out_dir(Path("logs/t/run/model_5.pt")) == Path("logs/t/run/exported_model_5")
    assert fuzz.parse_args([])[1] is None  # the fuzz writes nothing unless --json is given


@pytest.mark.parametrize(
    "main, argv, expected",
    [
        (bench.main, ["--quick", "--device", "cpu", "--out", DOCS / "benchmarks" / "cpu"], "is not empty"),
        (sens.main, ["--quick", "--json", DOCS / "sensitivity.json"], "sensitivity.json exists"),
        (sens.main, ["--quick", "--json", "TMP/s.json", "--fig-dir", DOCS / "figures"], "png exists"),
        (ev.main, ["--policy", "hover", "--out", DOCS / "figures" / "results"], "is not empty"),
    ],
    ids=["benchmark", "sensitivity-json", "sensitivity-figures", "evaluate"],
)
def test_committed_results_need_overwrite(main, argv, expected, tmp_path, capsys):
    _refused(main, [str(a).replace("TMP", str(tmp_path)) for a in argv], capsys, expected)


@pytest.mark.parametrize("script", ["evaluate", "benchmark", "export_usd", "export_policy", "fuzz"])
def test_existing_outputs_need_overwrite(script, tmp_path, capsys):
    full = tmp_path / "full"
    full.mkdir()
    (full / "metrics.json").write_text("{}")
    old = tmp_path / "old.usda"
    old.write_text("#usda 1.0\n")
    cases = {
        "evaluate": (ev.main, ["--policy", "hover", "--out", full], "is not empty; pass --overwrite"),
        "benchmark": (bench.main, ["--device", "cpu", "--quick", "--out", full], "is not empty; pass --overwrite"),
        "export_usd": (xu.main, ["--policy", "hover", "--out", old], "old.usda exists; pass --overwrite"),
        "export_policy": (xp.main, [tmp_path / "model_1.pt", full], "OUT_DIR"),
        "fuzz": (fuzz.main, ["--json", full / "metrics.json"], "exists; pass --overwrite"),
    }
    main, argv, expected = cases[script]
    _refused(main, argv, capsys, expected)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["full", "old.usda"]  # nothing new


def test_existing_still_needs_overwrite(tmp_path, capsys):
    still = tmp_path / "s.png"
    still.write_bytes(b"\x89PNG")
    argv = ["--policy", "hover", "--out", tmp_path / "new.usda", "--still", still]
    _refused(xu.main, argv, capsys, "s.png exists; pass --overwrite")
    assert not (tmp_path / "new.usda").exists()


@pytest.mark.parametrize(
    "script",
    [
        "evaluate",
        "export_usd",
        "export_usd-still",
        "benchmark",
        "sensitivity",
        "sensitivity-figs",
        "fuzz",
        "export_policy",
    ],
)
def test_unwritable_outputs_fail_before_any_work(script, a_file, tmp_path, capsys):
    usda = tmp_path / "x.usda"
    cases = {
        "evaluate": (ev.main, ["--policy", "hover", "--out", a_file / "eval"]),
        "export_usd": (xu.main, ["--policy", "hover", "--out", a_file / "x.usda"]),
        "export_usd-still": (xu.main, ["--policy", "hover", "--out", usda, "--still", a_file / "x.png"]),
        "benchmark": (bench.main, ["--device", "cpu", "--quick", "--out", a_file / "bench"]),
        "sensitivity": (sens.main, ["--quick", "--json", a_file / "s.json"]),
        "sensitivity-figs": (sens.main, ["--quick", "--json", tmp_path / "s.json", "--fig-dir", a_file]),
        "fuzz": (fuzz.main, ["--json", a_file / "f.json"]),
        "export_policy": (xp.main, [tmp_path / "model_1.pt", a_file / "exported"]),
    }
    main, argv = cases[script]
    expected = "is a file, not a folder" if script == "sensitivity-figs" else "a_file is not a folder"
    _refused(main, argv, capsys, expected)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_file"]  # no .usda, no JSON: the rollout never ran


def test_benchmark_typo_in_task_writes_nothing(tmp_path, capsys):
    out = tmp_path / "bench"
    _refused(bench.main, ["--task", "hop_sideways", "--device", "cpu", "--quick", "--out", out], capsys, "unknown task")
    assert not out.exists()


# ------------------------------------------------------------------------------------------------ sizes


@pytest.mark.parametrize(
    "main, argv, expected",
    [
        (ev.main, ["--policy", "hover", "--num-envs", 10**9], "--num-envs 1000000000 needs about"),
        (ev.main, ["--policy", "hover", "--num-envs", 2**31], "must be an integer in [1, 2^31 - 1]"),
        (ev.main, ["--policy", "hover", "--num-envs", 10**4, "--duration", 10**5], "the recording of 10000000 steps"),
        (ev.main, ["--policy", "hover", "--sweep", "--trials", 10**8], "--trials x speeds = 400000000 needs"),
        (ev.main, ["--policy", "hover", "--device", "cuda:99"], "device cuda:99 is not available"),
        (ev.main, ["--policy", "hover", "--device", "gpu"], "unknown device 'gpu'"),
        (xu.main, ["--policy", "hover", "--out", "TMP/x.usda", "--num-envs", 2**31], "2^31 - 1"),
        (bench.main, ["--device", "cpu", "--num-envs", 10**9], "--num-envs 1000000000 needs about"),
        (bench.main, ["--device", "cpu", "--num-envs", 4, 2**31], "must be an integer in [1, 2^31 - 1]"),
        (bench.main, ["--device", "cpu", "--sweep-options", "--sweep-num-envs", 10**9], "--sweep-num-envs"),
        (fuzz.main, ["--num-envs", 10**9], "--num-envs 1000000000 needs about"),
    ],
    ids=[
        "eval-1e9",
        "eval-2^31",
        "eval-recording",
        "eval-sweep",
        "eval-no-cuda",
        "eval-bad-device",
        "usd-2^31",
        "bench-1e9",
        "bench-2^31",
        "bench-sweep",
        "fuzz-1e9",
    ],
)
def test_sizes_that_cannot_fit_are_refused(main, argv, expected, tmp_path, capsys):
    _refused(main, [str(a).replace("TMP", str(tmp_path)) for a in argv], capsys, expected)
    assert not any(tmp_path.iterdir())


def test_a_float_num_envs_is_an_argparse_error(capsys):
    with pytest.raises(SystemExit) as exc:
        ev.main(["--policy", "hover", "--num-envs", "1e9"])
    err = capsys.readouterr().err.strip()
    assert exc.value.code == 2 and len(err.splitlines()) == 1
    assert err.startswith("error: argument --num-envs: invalid int value: '1e9'") and "--help" in err


@pytest.mark.parametrize("script", ["evaluate", "export_usd"])
def test_a_duration_shorter_than_one_step_is_refused(script, tmp_path, capsys):
    if script == "evaluate":
        main, argv = ev.main, ["--policy", "hover", "--duration", "0.001", "--out", tmp_path / "e"]
    else:
        main, argv = xu.main, ["--policy", "hover", "--duration", "0.001", "--out", tmp_path / "x.usda"]
    _refused(main, argv, capsys, "--duration 0.001 s is shorter than one control step (0.01 s)")
    assert not any(tmp_path.iterdir())


def test_check_num_envs_counts_host_and_device():
    from hopnewton.util.limits import ENV_BYTES_PER_ENV, ResourceError, check_num_envs, host_memory_bytes

    assert check_num_envs(16, "cpu") == 16 * ENV_BYTES_PER_ENV
    ram = host_memory_bytes()
    with pytest.raises(ResourceError, match="of memory"):
        check_num_envs(1, "cpu", host_bytes=2 * ram)
    with pytest.raises(ResourceError, match="must be an integer"):
        check_num_envs(True, "cpu")


# ---------------------------------------------------------------------------------------- export_policy


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    """The committed hop_forward run (checkpoint + config.json), copied."""
    run = tmp_path_factory.mktemp("run")
    shutil.copy(CKPT, run / CKPT.name)
    shutil.copy(MODEL / "config.json", run / "config.json")
    return run


def _variant(run_dir: Path, tmp_path: Path, edit) -> Path:
    """A copy of the run whose config.json is ``edit(config)`` (a dict, or text to write as is)."""
    shutil.copy(run_dir / CKPT.name, tmp_path / CKPT.name)
    config = edit(json.loads((run_dir / "config.json").read_text()))
    (tmp_path / "config.json").write_text(config if isinstance(config, str) else json.dumps(config))
    return tmp_path / CKPT.name


def _set(config: dict, path: str, value) -> dict:
    *head, last = path.split(".")
    node = config
    for key in head:
        node = node[key]
    if value is _DELETE:
        del node[last]
    else:
        node[last] = value
    return config


_DELETE = object()


def _bad_asset(tmp_path: Path) -> str:
    bad = tmp_path / "bad.usda"
    bad.write_text(DEFAULT_ASSET.read_text().replace("float physics:mass = 0.089", "float physics:mass = -0.089"))
    return str(bad)


@pytest.mark.parametrize(
    "case, expected",
    [
        ("other-shape", "does not fit the actor of its run's config.json: size mismatch for mlp.0.weight"),
        ("corrupt-json", "cannot read"),
        ("json-list", "is not a JSON object"),
        ("unknown-task", "unknown task 'hop_sideways'"),
        ("no-ppo", "has no 'ppo' section"),
        ("ppo-without-actor", "cannot build a runner: KeyError: 'actor'"),
        ("bad-env-range", "randomization.mass_scale must be above 0"),
        ("bad-asset", "/World/Hopper/body physics:mass must be a positive finite number, got -0.089"),
        ("garbage-checkpoint", "cannot read checkpoint"),
    ],
)
def test_export_policy_refuses_unfit_runs(case, expected, run_dir, tmp_path, capsys):
    edits = {
        "other-shape": lambda c: _set(c, "ppo.actor.hidden_dims", [64, 64]),
        "corrupt-json": lambda c: "{not json",
        "json-list": lambda c: "[1, 2]",
        "unknown-task": lambda c: _set(c, "task", "hop_sideways"),
        "no-ppo": lambda c: _set(c, "ppo", _DELETE),
        "ppo-without-actor": lambda c: _set(c, "ppo.actor", _DELETE),
        "bad-env-range": lambda c: _set(c, "env.randomization.mass_scale", [-1.0, 1.0]),
        "bad-asset": lambda c: _set(c, "env.sim.asset", _bad_asset(tmp_path)),
        "garbage-checkpoint": lambda c: c,
    }
    checkpoint = _variant(run_dir, tmp_path, edits[case])
    if case == "garbage-checkpoint":
        checkpoint.write_bytes(b"not a checkpoint")
    _refused(xp.main, [checkpoint], capsys, expected)
    assert not (tmp_path / f"exported_{CKPT.stem}").exists()


def test_export_policy_writes_once_then_needs_overwrite(run_dir, tmp_path, capsys):
    checkpoint = _variant(run_dir, tmp_path, lambda c: c)
    assert xp.main([str(checkpoint)]) == 0
    out = tmp_path / f"exported_{CKPT.stem}"
    assert sorted(p.name for p in out.iterdir()) == ["metadata.json", "policy.onnx", "policy.pt"]
    capsys.readouterr()
    _refused(xp.main, [checkpoint], capsys, "is not empty; pass --overwrite")


# ------------------------------------------------------------------------------------ physical values


_BODY_INERTIA = "float3 physics:diagonalInertia = (0.00003451267,"
_ROTOR_0 = "double3 xformOp:translate = (0.03252691193458118, -0.03252691193458118, 0)"


@pytest.mark.parametrize(
    "old, new, expected",
    [
        ("float physics:mass = 0.089", "float physics:mass = -0.089", "body physics:mass must be a positive"),
        ("float physics:mass = 0.089", "float physics:mass = 0", "body physics:mass must be a positive finite"),
        ("float physics:mass = 0.089", "float physics:mass = nan", "body physics:mass must be a positive finite"),
        ("float physics:mass = 0.01", "float physics:mass = -0.01", "foot physics:mass must be a positive finite"),
        (_BODY_INERTIA, "float3 physics:diagonalInertia = (-0.00003451267,", "body physics:diagonalInertia must be"),
        (_BODY_INERTIA, "float3 physics:diagonalInertia = (0.001,", "violates the triangle inequality"),
        ("mjc:stiffness = 75", "mjc:stiffness = -75", "leg_joint mjc:stiffness must be a positive finite number"),
        ("mjc:stiffness = 75", "mjc:stiffness = nan", "leg_joint mjc:stiffness must be a positive finite number"),
        ("newton:damping = 0.05", "newton:damping = -0.05", "leg_joint newton:damping must be a finite number >= 0"),
        (_ROTOR_0, "double3 xformOp:translate = (nan, 0, 0)", "rotor_0 xformOp:translate must be finite"),
        ("physics:upperLimit = 0.1", "physics:upperLimit = -0.1", "leg_joint physics:upperLimit must be a positive"),
        ("physics:upperLimit = 0.1", "physics:upperLimit = 0.5", "must be below the leg's rest length"),
        ("physics:lowerLimit = 0", "physics:lowerLimit = -0.05", "leg_joint physics:lowerLimit must be in [0"),
        ("double radius = 0.01\n", "double radius = inf\n", "foot_collider radius must be a positive finite"),
    ],
    ids=[
        "mass<0",
        "mass=0",
        "mass=nan",
        "foot-mass<0",
        "inertia<0",
        "inertia-triangle",
        "stiffness<0",
        "stiffness=nan",
        "damping<0",
        "rotor=nan",
        "leg-limit<0",
        "leg-limit>rest",
        "lower-limit<0",
        "radius=inf",
    ],
)
def test_bad_physical_values_in_the_usd_are_named(old, new, expected, tmp_path):
    from hopnewton.physics.asset import AssetError, read_asset

    text = DEFAULT_ASSET.read_text()
    assert old in text
    bad = tmp_path / "bad.usda"
    bad.write_text(text.replace(old, new, 1))
    with pytest.raises(AssetError, match=None) as exc:
        read_asset(bad)
    message = str(exc.value)
    assert expected in message and "\n" not in message and str(bad) in message


def _env_cfg(**kw):
    from hopnewton.env.config import EnvConfig

    return EnvConfig(**kw)


def _rand_cfg(**kw):
    from hopnewton.env.config import RandomizationConfig

    return RandomizationConfig(**kw)


def _sim_cfg(**kw):
    from hopnewton.env.config import EnvConfig
    from hopnewton.physics.sim import SimConfig

    return EnvConfig(sim=SimConfig(**kw))


@pytest.mark.parametrize(
    "make, kwargs, expected",
    [
        (_rand_cfg, {"mass_scale": (-1.0, 1.0)}, "randomization.mass_scale must be above 0"),
        (_rand_cfg, {"mass_scale": (1.2, 0.8)}, "randomization.mass_scale: low 1.2 > high 0.8"),
        (_rand_cfg, {"mass_scale": (math.nan, 1.0)}, "randomization.mass_scale must be finite"),
        (_rand_cfg, {"contact_dampratio": (0.0, 1.0)}, "randomization.contact_dampratio must be above 0"),
        (_rand_cfg, {"motor_gain": (-0.1, 1.0)}, "randomization.motor_gain must be >= 0"),
        (_env_cfg, {"num_envs": 0}, "num_envs must be a positive integer"),
        (_env_cfg, {"seed": -1}, "seed must be an integer in [0, 2^31)"),
        (_env_cfg, {"init_tilt_rad": math.nan}, "init_tilt_rad must be finite"),
        (_env_cfg, {"init_rate_rad_s": -1.0}, "init_rate_rad_s must be >= 0"),
        (_env_cfg, {"vx_cmd_range": (2.0, 0.0)}, "vx_cmd_range: low 2 > high 0"),
        (_env_cfg, {"vx_cmd_range": (0.0, math.inf)}, "vx_cmd_range must be finite"),
        (_env_cfg, {"z_tgt_range": (0.0, 0.5)}, "z_tgt_range must be above 0"),
        (_env_cfg, {"init_z_range": (-0.1, 0.5)}, "init_z_range must be above 0"),
        (_env_cfg, {"max_tilt_rad": 0.0}, "max_tilt_rad must be in (0, pi]"),
        (_env_cfg, {"max_height_m": 0.01}, "max_height_m (0.01) must exceed min_body_height_m"),
        (_env_cfg, {"episode_length_s": 0.001}, "episode_length_s must be from one control step"),
        (_env_cfg, {"max_lateral_m": math.nan}, "max_lateral_m must be finite"),
        (_sim_cfg, {"physics_dt_s": math.nan}, "physics_dt_s must be"),
    ],
)
def test_bad_config_values_are_named(make, kwargs, expected):
    with pytest.raises(ValueError) as exc:
        make(**kwargs)
    assert expected in str(exc.value)


def test_fields_assigned_after_construction_are_checked_by_the_env():
    from hopnewton.env.config import EnvConfig
    from hopnewton.env.env import HopEnv
    from hopnewton.util.config_tree import OverrideError, apply_override

    cfg = EnvConfig(num_envs=2)
    cfg.randomization.mass_scale = (-1.0, 1.0)
    with pytest.raises(ValueError, match="randomization.mass_scale must be above 0"):
        HopEnv(cfg)
    with pytest.raises(OverrideError, match="randomization.mass_scale must be above 0"):  # train.py's key=value
        apply_override({"env": EnvConfig(), "ppo": {}}, "env.randomization.mass_scale=(-1.0, 1.0)")


# ------------------------------------------------------------------------------------------------ fuzz


def test_fuzz_at_toy_size_leaks_nothing():
    report = fuzz.run_fuzz(fuzz.FuzzConfig(num_envs=8, steps=60, seed=1, p_state=0.25), log=lambda _: None)
    assert report["ok"], fuzz.summary(report)
    assert set(report["leaks"].values()) == {0} and set(report["counter_mismatch"].values()) == {0}
    injected = report["injected"]
    assert injected["nonfinite_actions"] > 0 and injected["extreme_actions"] > 0 and injected["commands"] > 0
    assert report["logged"]["nonfinite_actions"] == injected["nonfinite_actions"]
    assert report["nonfinite_states_caught"] >= injected["nonfinite_states"] > 0
    assert report["resets"]["nonfinite"] >= injected["nonfinite_states"]


def test_fuzz_bad_options(capsys):
    _refused(fuzz.main, ["--p-nonfinite", "1.5"], capsys, "--p-nonfinite must be in [0, 1]")
    _refused(fuzz.main, ["--task", "hop_sideways"], capsys, "unknown task")


@pytest.mark.parametrize(
    "main, argv, expected",
    [
        (ev.main, ["--policy", "hover", "--seed", "-1", "--out", "TMP/e"], "--seed must be in [0, 2^31)"),
        (ev.main, ["--policy", "hover", "--duration", "1e308", "--out", "TMP/e"], "episode_length_s must be from"),
        (xu.main, ["--policy", "hover", "--seed", "100000000000000000000000", "--out", "TMP/x.usda"], "--seed must be"),
        (fuzz.main, ["--seed", "-1"], "--seed must be in [0, 2^31)"),
        (xu.main, ["--policy", "hover", "--fps", "1e10", "--out", "TMP/x.usda"], "at most the control rate, 100 Hz"),
    ],
    ids=["evaluate-seed", "evaluate-huge-duration", "export_usd-seed", "fuzz-seed", "export_usd-fps"],
)
def test_seeds_and_huge_durations_are_one_line(main, argv, expected, tmp_path, capsys):
    _refused(main, [str(a).replace("TMP", str(tmp_path)) for a in argv], capsys, expected)
    assert not any(tmp_path.iterdir())
