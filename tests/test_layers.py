"""Imports run one way, from the physics up to the tools: no module of hopnewton imports one of a higher layer
(lazy imports inside functions included), and the task registry (tasks/) sits above the MDP and below the tools."""

import ast
from pathlib import Path

import pytest

from hopnewton import REPO_ROOT

LAYERS = {
    0: ("__init__", "cli", "outputs", "limits", "graph", "fields"),  # plumbing: no physics
    1: ("model", "motor", "analytic", "sim"),  # the hopper and its physics
    2: ("observations", "rewards", "curriculum", "env_config", "env_kernels", "env"),  # the MDP and its VecEnv
    3: ("tasks",),  # the task registry (tasks/, outside the package)
    4: ("config", "policy", "runner", "controllers"),  # the rsl-rl side and the baselines
    5: (  # the tools behind scripts/
        "train", "train_args", "export_policy", "evaluate", "eval_args", "rollout", "policies", "metrics",
        "figures", "compare", "evaluate_grid", "curves", "render", "play", "export_usd", "export_usd_newton", "report",
        "report_tables", "reproduce", "resume", "benchmark", "sensitivity", "optimal", "fuzz", "sweep", "sweep_tables",
    ),
}  # fmt: skip
LAYER_OF = {name: layer for layer, names in LAYERS.items() for name in names}


def _imports(path: Path) -> set[str]:
    """hopnewton modules (and "tasks") that ``path`` imports anywhere in it."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        names = []
        if isinstance(node, ast.ImportFrom) and node.module:
            names = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
        elif isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        for name in names:
            parts = name.split(".")
            if parts[0] == "tasks":
                found.add("tasks")
            elif parts[0] == "hopnewton" and len(parts) > 1 and parts[1] in LAYER_OF:
                found.add(parts[1])
    return found


PACKAGE = REPO_ROOT / "hopnewton"
# a subpackage (hopnewton/sensitivity/) is one entry of LAYERS: its modules take its layer
FILES = {str(p.relative_to(PACKAGE).with_suffix("")): p for p in sorted(PACKAGE.rglob("*.py"))}
MODULES = sorted(FILES)


def _layer(module: str) -> int:
    top = module.split("/")[0]
    return LAYER_OF[top if top in LAYER_OF else module]


def test_every_module_has_a_layer():
    missing = [m for m in MODULES if m.split("/")[0] not in LAYER_OF]
    assert not missing, f"give these a layer in LAYERS: {missing}"


@pytest.mark.parametrize("module", MODULES)
def test_no_module_imports_one_above_it(module):
    upward = {dep: LAYER_OF[dep] for dep in _imports(FILES[module])}
    upward = {dep: layer for dep, layer in upward.items() if layer > _layer(module)}
    assert not upward, f"{module} (layer {_layer(module)}) imports {upward}"


def test_tasks_import_only_the_mdp_and_below():
    for path in (REPO_ROOT / "tasks").glob("*.py"):
        upward = {dep for dep in _imports(path) - {"tasks"} if LAYER_OF[dep] > LAYER_OF["tasks"]}
        assert not upward, f"tasks/{path.name} imports {upward}"


def test_a_task_config_is_built_without_torch():
    import subprocess
    import sys

    code = "import sys, tasks; [tasks.load(t) for t in tasks.TASKS]; sys.exit('torch' in sys.modules)"
    proc = subprocess.run([sys.executable, "-c", code], cwd=REPO_ROOT, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:] or "building a task's configs imported torch"


def test_console_entry_points_are_the_scripts():
    """Every ``[project.scripts]`` entry names a module's ``main``, the one its scripts/ file calls."""
    import importlib
    import tomllib

    scripts = tomllib.loads((REPO_ROOT / "pyproject.toml").read_text())["project"]["scripts"]
    assert scripts
    for name, target in scripts.items():
        module, func = target.split(":")
        assert callable(getattr(importlib.import_module(module), func)), name
        script = REPO_ROOT / "scripts" / f"{module.split('.')[-1]}.py"
        assert f"from {module} import main" in script.read_text(), name


@pytest.mark.parametrize("module", MODULES)
def test_no_module_is_much_over_500_lines(module):
    assert len(FILES[module].read_text().splitlines()) <= 520, f"{module}: split it along its seams"
