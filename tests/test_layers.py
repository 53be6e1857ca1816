"""Imports run one way, from the physics up to the tools: no module of hopnewton imports one of a higher layer
(lazy imports inside functions included), and the task registry (tasks/) sits above the MDP and below the tools."""

import ast
from pathlib import Path

import pytest

from hopnewton import REPO_ROOT

LAYERS = {
    0: ("__init__", "util"),  # plumbing: no physics
    1: ("physics",),  # the hopper and its physics
    2: ("env",),  # the MDP and its VecEnv
    3: ("tasks",),  # the task registry (tasks/, outside the package)
    4: ("rl", "rl.run_config", "rl.export", "rl.runner", "eval.baselines"),  # the rsl-rl side and the baselines
    5: (  # the tools behind scripts/
        "rl.train", "rl.train_args", "rl.resume", "apps", "eval", "tools",
    ),
}  # fmt: skip
LAYER_OF = {name: layer for layer, names in LAYERS.items() for name in names}


def _layer_of(name: str) -> int | None:
    """The layer of a module named relative to hopnewton (``eval.grid``): its own entry, else its package's."""
    parts = name.split(".")
    for i in range(len(parts), 0, -1):
        if ".".join(parts[:i]) in LAYER_OF:
            return LAYER_OF[".".join(parts[:i])]
    return None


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
            elif parts[0] == "hopnewton" and len(parts) > 1 and _layer_of(".".join(parts[1:])) is not None:
                found.add(_module(parts[1:]))
    return found


def _module(parts: list[str]) -> str:
    """The longest prefix of ``parts`` that is a module or package of hopnewton (``eval.grid.GRID_SPEEDS`` ->
    ``eval.grid``)."""
    for i in range(len(parts), 0, -1):
        path = PACKAGE.joinpath(*parts[:i])
        if path.with_suffix(".py").is_file() or (path / "__init__.py").is_file():
            return ".".join(parts[:i])
    return parts[0]


PACKAGE = REPO_ROOT / "hopnewton"
# a subpackage (hopnewton/tools/sensitivity/) is one entry of LAYERS: its modules take its layer
FILES = {".".join(p.relative_to(PACKAGE).with_suffix("").parts): p for p in sorted(PACKAGE.rglob("*.py"))}
MODULES = sorted(FILES)


def _layer(module: str) -> int:
    return _layer_of(module.removesuffix(".__init__"))


def test_every_module_has_a_layer():
    missing = [m for m in MODULES if _layer(m) is None]
    assert not missing, f"give these a layer in LAYERS: {missing}"


@pytest.mark.parametrize("module", MODULES)
def test_no_module_imports_one_above_it(module):
    upward = {dep: _layer_of(dep) for dep in _imports(FILES[module])}
    upward = {dep: layer for dep, layer in upward.items() if layer > _layer(module)}
    assert not upward, f"{module} (layer {_layer(module)}) imports {upward}"


def test_tasks_import_only_the_mdp_and_below():
    for path in (REPO_ROOT / "tasks").glob("*.py"):
        upward = {dep for dep in _imports(path) - {"tasks"} if _layer_of(dep) > LAYER_OF["tasks"]}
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
        script = REPO_ROOT / "scripts" / f"{name.removeprefix('hopnewton-').replace('-', '_')}.py"
        assert f"from {module} import main" in script.read_text(), name


@pytest.mark.parametrize("module", MODULES)
def test_no_module_is_much_over_500_lines(module):
    assert len(FILES[module].read_text().splitlines()) <= 520, f"{module}: split it along its seams"
