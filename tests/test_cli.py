"""Every script's command line is one dataclass (hopnewton.util.cli.parse, tyro): each field has a docstring and
``--help`` shows it; a bad flag or a bad value is one line, ``error: ... (see <prog> --help)``, exit status 2."""

import ast
import dataclasses
import importlib.util
import inspect
import re
import sys
import textwrap
import typing

import pytest
from tyro.conf import Suppress

from hopnewton import REPO_ROOT
from hopnewton.apps import evaluate, export_policy, export_usd, play, train
from hopnewton.eval.play import PlayArgs
from hopnewton.eval.settings import EvalArgs
from hopnewton.rl.train_args import TrainArgs
from hopnewton.tools import fuzz, sweep
from hopnewton.tools.benchmark import cli as benchmark
from hopnewton.tools.optimal import optimal_hop
from hopnewton.tools.reproduce import run as reproduce
from hopnewton.tools.sensitivity import cli as sensitivity


def _script(name: str):
    """scripts/<name>.py as a module (its ``main`` reads sys.argv)."""
    spec = importlib.util.spec_from_file_location(f"script_{name}", REPO_ROOT / "scripts" / f"{name}.py")
    module = sys.modules[spec.name] = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _argv_main(module):
    """``module.main`` called with ``argv`` as the command line (sys.argv[1:])."""

    def call(argv):
        saved = sys.argv
        sys.argv = [f"{module.__name__}.py", *argv]
        try:
            return module.main()
        finally:
            sys.argv = saved

    return call


def _cases():
    """(name, dataclass, call(argv), arguments that parse, a bad value, its message) of every script."""
    motor, curves = _script("plot_motor"), _script("plot_training")
    return [
        ("train", TrainArgs, train.parse_args, [], ["--num-envs", "x"], "argument --num-envs: invalid int value: 'x'"),
        ("evaluate", EvalArgs, evaluate.parse_args, ["--policy", "hover"], ["--step", "1", "x"],
         "argument --step: invalid float value: 'x'"),
        ("play", PlayArgs, play.parse_args, ["--checkpoint", "c.pt"], ["--viewer", "vr"],
         "argument --viewer: invalid choice: 'vr' (choose from 'gl', 'rerun', 'null')"),
        ("export_usd", export_usd.ExportArgs, export_usd.parse_args, ["--policy", "zero", "--out", "x.usda"],
         ["--fps", "fast"], "argument --fps: invalid float value: 'fast'"),
        ("export_policy", export_policy.ExportPolicyArgs, export_policy.main, ["m.pt"], ["o", "p"],
         "unrecognized arguments: p"),
        ("sweep", sweep.SweepArgs, sweep.parse_args, ["s.toml", "--out", "o"], ["--parallel", "two"],
         "argument --parallel: invalid int value: 'two'"),
        ("fuzz", fuzz.FuzzArgs, fuzz.parse_args, [], ["--p-state", "x"], "argument --p-state: invalid float value"),
        ("benchmark", benchmark.BenchArgs, benchmark.parse_args, ["--device", "cpu"], ["--skip", "gpu"],
         "argument --skip: invalid choice: 'gpu' (choose from 'physics', 'env', 'train', 'mujoco-c')"),
        ("sensitivity", sensitivity.SensitivityArgs, sensitivity.parse_args, [], ["--seeds", "1", "x"],
         "argument --seeds: invalid int value: 'x'"),
        ("optimal_hop", optimal_hop.OptimalArgs, optimal_hop.parse_args, [], ["--cells", "1"],
         "argument --cells: invalid V:Z cell value: '1'"),
        ("reproduce", reproduce.ReproduceArgs, reproduce.parse_args, [], ["--seed", "s"],
         "argument --seed: invalid int value: 's'"),
        ("reproduce worker", reproduce.WorkerArgs, lambda argv: reproduce.main([*argv, "--worker", "t"]),
         ["--out", "o", "--device", "cpu"], ["--seed", "x"], "argument --seed: invalid int value: 'x'"),
        ("plot_motor", motor.PlotMotorArgs, _argv_main(motor), [], ["--dpi", "x"],
         "argument --dpi: invalid int value: 'x'"),
        ("plot_training", curves.PlotTrainingArgs, _argv_main(curves), ["--out", "f.png"], [],
         "argument runs: expected at least one argument"),
    ]  # fmt: skip


CASES = _cases()
IDS = [c[0] for c in CASES]


def _field_docstrings(cls) -> dict[str, str]:
    """{field: docstring} of ``cls`` and its bases, read from the source (the string below each field)."""
    docs: dict[str, str] = {}
    for klass in reversed(cls.__mro__[:-1]):
        body = ast.parse(textwrap.dedent(inspect.getsource(klass))).body[0].body
        for node, after in zip(body, body[1:], strict=False):
            if (
                isinstance(node, ast.AnnAssign)
                and isinstance(after, ast.Expr)
                and isinstance(after.value, ast.Constant)
            ):
                docs[node.target.id] = inspect.cleandoc(after.value.value)
    return docs


def _flat(text: str) -> str:
    """Help text without its box and with every run of blanks one space (a docstring wraps at any word)."""
    return " ".join(re.sub(r"[│╭╮╰╯─]", " ", text).split())


def _shown(cls) -> list[str]:
    """The fields of ``cls`` that are on the command line (not ``Suppress``)."""
    hints = typing.get_type_hints(cls, include_extras=True)
    return [f.name for f in dataclasses.fields(cls) if Suppress not in getattr(hints[f.name], "__metadata__", ())]


def _one_line_error(call, argv, capsys) -> str:
    with pytest.raises(SystemExit) as exc:
        call(argv)
    captured = capsys.readouterr()
    assert exc.value.code == 2, captured
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in captured.err, captured.err
    assert lines[0].startswith("error: ") and lines[0].endswith(" --help)"), lines
    return lines[0]


@pytest.mark.parametrize("case", CASES, ids=IDS)
def test_help_shows_every_fields_docstring(case, capsys):
    _, cls, call, *_ = case
    docs = _field_docstrings(cls)
    fields = _shown(cls)
    assert not [f for f in fields if f not in docs], "every field of a CLI dataclass has a docstring"
    with pytest.raises(SystemExit) as exc:
        call(["--help"])
    assert exc.value.code == 0
    shown = _flat(capsys.readouterr().out)
    for name in fields:
        assert _flat(docs[name]) in shown, name


@pytest.mark.parametrize("case", CASES, ids=IDS)
def test_a_bad_flag_is_one_line_and_exit_2(case, capsys):
    _, _, call, good, *_ = case
    line = _one_line_error(call, [*good, "--no-such-flag"], capsys)
    assert "unrecognized arguments: --no-such-flag" in line, line


@pytest.mark.parametrize("case", CASES, ids=IDS)
def test_a_bad_value_is_one_line_and_exit_2(case, capsys):
    _, _, call, good, bad, message = case
    line = _one_line_error(call, [*good, *bad], capsys)
    assert message in line, line


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--policy", "hover", "--checkpoint", "c.pt"], "argument --checkpoint: not allowed with argument --policy"),
        ([], "one of the arguments --checkpoint --policy --compare is required"),
        (["--policy", "hover", "--restitution", "0.1", "--contact-dampratio", "1"], "not allowed with argument"),
        (["--policy", "hover", "--step", "1"], "argument --step: expected 2 arguments"),
        (["--policy", "hover", "--sweep-speeds"], "argument --sweep-speeds: expected at least one argument"),
        (["--compare"], "argument --compare: expected at least one argument"),
        (["--policy", "hover", "--num-envs", "1e9"], "argument --num-envs: invalid int value: '1e9'"),
        (["--policy", "hover", "--vx", "fast"], "argument --vx: invalid float value: 'fast'"),
        (["--policy", "bogus"], "argument --policy: invalid choice: 'bogus' (choose from 'zero', 'hover')"),
    ],
)
def test_evaluate_usage_errors_read_as_argparse_wrote_them(argv, message, capsys):
    assert message in _one_line_error(evaluate.parse_args, argv, capsys)


def test_flags_that_differ_from_their_field_names(tmp_path):
    """--duration, --step-time, --spacing, --no-figures, --no-eval, --continue, positional overrides and specs."""
    argv = ["--policy", "hover", "--duration", "2", "--step", "0", "1", "--step-time", "1", "--no-figures"]
    e = evaluate.parse_args([*argv, "--no-progress"])
    assert (e.duration_s, e.step, e.step_time_s, e.figures, e.progress) == (2.0, (0.0, 1.0), 1.0, False, False)
    x = export_usd.parse_args(["--policy", "zero", "--out", "a/x.usda", "--spacing", "2", "--still", "none"])
    assert (x.spacing_m, x.still, x.num_envs, x.duration_s) == (2.0, None, 2, 5.0)
    assert export_usd.parse_args(["--policy", "zero", "--out", "a/x.usda"]).still.name == "x_still.png"
    s = sweep.parse_args(["s.toml", "--out", "o", "--no-eval", "--no-train", "--only", "a", "b"])
    assert (s.spec.name, s.evaluate, s.train, s.only) == ("s.toml", False, False, ("a", "b"))
    (tmp_path / "tasks").mkdir()
    r = reproduce.parse_args(["--continue", "--quick", "--out", str(tmp_path), "--tasks", "hop_in_place"])
    assert r.resume and r.quick and r.device == "cpu" and r.tasks == ("hop_in_place",)
    t = train.parse_args(["a=1", "--seed", "3", "b=2", "--no-final-eval", "--init-from", "m.pt"])
    assert (t.overrides, t.seed, t.final_eval, t.init_from) == (["a=1", "b=2"], 3, False, "m.pt")
    assert t.argv == ("a=1", "--seed", "3", "b=2", "--no-final-eval", "--init-from", "m.pt")
    p = play.parse_args(["--checkpoint", "c.pt", "--duration", "1"])
    assert (p.num_envs, p.duration_s, p.viewer) == (1, 1.0, "gl")


def test_play_and_export_usd_evaluate_with_their_shared_options():
    """RolloutArgs' fields pass through eval_args unchanged; the rest are the evaluation's own settings."""
    p = play.parse_args(["--checkpoint", "c.pt", "--task", "hop_in_place", "--vx", "0", "--z", "0.5", "--seed", "4"])
    e = p.eval_args(checkpoint=p.checkpoint, out=REPO_ROOT / "out", figures=False, num_envs=3)
    assert (e.checkpoint, e.task, e.vx, e.z, e.seed, e.num_envs, e.figures) == ("c.pt", "hop_in_place", 0.0, 0.5,
                                                                                4, 3, False)  # fmt: skip
    assert (e.duration_s, e.device, e.policy, e.compare) == (p.duration_s, "cpu", None, ())
