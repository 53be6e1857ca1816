"""Imports run one way, from the plumbing up to the tools: each module of hopnewton lives in one subpackage of a layer,
imports (lazy ones inside functions included) only from its own layer or below, and the module import graph of the
whole package has no cycle. The task registry (tasks/) sits above the env and below training; the studies (studies/,
not installed) and scripts/ sit above everything: they may import any of it, and nothing imports them."""

import ast
from pathlib import Path

import pytest

from hopnewton import REPO_ROOT

LAYERS = ("util", "physics", "env", "tasks", "rl", "eval", "apps", "tools")
"""util < physics < env < tasks < rl < eval < apps < tools; ``hopnewton/__init__.py`` (paths, G) is with util."""
LAYER_OF = {name: layer for layer, name in enumerate(LAYERS)}

PACKAGE = REPO_ROOT / "hopnewton"
ABOVE = {"studies", "scripts"}
"""Top-level folders above the package: they may import all of it, and are not installed."""


def _name(path: Path) -> str:
    """The dotted module name of a file of hopnewton (a package's ``__init__.py`` is the package)."""
    parts = ("hopnewton", *path.relative_to(PACKAGE).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


FILES = {_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}
MODULES = sorted(FILES)


def _module(name: str) -> str | None:
    """The module (or package) of hopnewton that ``name`` names or lies in: its longest prefix that is one."""
    parts = name.split(".")
    for i in range(len(parts), 0, -1):
        if ".".join(parts[:i]) in FILES:
            return ".".join(parts[:i])
    return None


def _imports(path: Path, module: str | None = None) -> set[str]:
    """Every module of hopnewton (and ``tasks``) that ``path`` imports anywhere in it: module level, inside functions,
    under ``if TYPE_CHECKING``. ``from P import x`` counts as an import of ``P.x`` where that is a module, else of
    ``P``; relative imports are resolved against ``module``."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                package = module.split(".") if path.name == "__init__.py" else module.split(".")[:-1]
                base = ".".join(package[: len(package) - node.level + 1] + ([base] if base else []))
            names = [
                f"{base}.{a.name}" if _module(f"{base}.{a.name}") == f"{base}.{a.name}" else base for a in node.names
            ]
        elif isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        else:
            continue
        for name in names:
            if name.split(".")[0] == "tasks":
                found.add("tasks")
            elif name.split(".")[0] == "hopnewton" and _module(name):
                found.add(_module(name))
    found.discard(module)
    return found


def _layer(module: str) -> int:
    """The layer of a module of hopnewton, of ``tasks``, or of the package root (with util)."""
    if module == "tasks":
        return LAYER_OF["tasks"]
    parts = module.split(".")
    return LAYER_OF["util"] if len(parts) == 1 else LAYER_OF[parts[1]]


def test_every_module_is_in_a_layer():
    """No flat module is left beside the subpackages: each file is in the subpackage of one layer."""
    stray = [m for m in MODULES if m != "hopnewton" and m.split(".")[1] not in LAYER_OF]
    assert not stray, f"move these into a subpackage of {LAYERS}: {stray}"


@pytest.mark.parametrize("module", MODULES)
def test_no_module_imports_one_above_it(module):
    upward = {dep: LAYERS[_layer(dep)] for dep in _imports(FILES[module], module) if _layer(dep) > _layer(module)}
    assert not upward, f"{module} (layer {LAYERS[_layer(module)]}) imports {upward}"


def _top_level_imports(path: Path) -> set[str]:
    """The top-level names of every module that ``path`` imports anywhere in it (absolute imports)."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and not node.level and node.module:
            found.add(node.module.split(".")[0])
        elif isinstance(node, ast.Import):
            found.update(a.name.split(".")[0] for a in node.names)
    return found


def test_nothing_in_the_package_or_the_tasks_imports_the_studies_or_the_scripts():
    paths = [*FILES.values(), *(REPO_ROOT / "tasks").glob("*.py")]
    users = {str(p.relative_to(REPO_ROOT)): found for p in paths if (found := _top_level_imports(p) & ABOVE)}
    assert not users, f"these import what is not installed: {users}"


def test_tasks_import_only_the_env_and_below():
    for path in (REPO_ROOT / "tasks").glob("*.py"):
        upward = {dep for dep in _imports(path) - {"tasks"} if _layer(dep) > LAYER_OF["tasks"]}
        assert not upward, f"tasks/{path.name} imports {upward}"


def _cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One cycle of ``graph`` as the list of its modules (the first one repeated at the end), or None."""
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    path: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        path.append(node)
        for dep in sorted(graph.get(node, ())):
            if state.get(dep) == 1:
                return [*path[path.index(dep) :], dep]
            if dep not in state and (found := visit(dep)):
                return found
        path.pop()
        state[node] = 2
        return None

    for node in sorted(graph):
        if node not in state and (found := visit(node)):
            return found
    return None


def test_the_module_import_graph_has_no_cycle():
    """Every Import / ImportFrom node of every module (function-level imports included) is an edge of the graph."""
    graph = {module: _imports(path, module) - {"tasks"} for module, path in FILES.items()}
    assert sum(len(deps) for deps in graph.values()) > 100  # the walk sees the package's imports
    cycle = _cycle(graph)
    assert cycle is None, "import cycle: " + " -> ".join(cycle)


def test_the_cycle_check_finds_a_cycle():
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == ["a", "b", "c", "a"]
    assert _cycle({"a": {"b"}, "b": set(), "c": {"a", "b"}}) is None


def test_a_task_config_is_built_without_torch():
    import subprocess
    import sys

    code = "import sys, tasks; [tasks.load(t) for t in tasks.TASKS]; sys.exit('torch' in sys.modules)"
    proc = subprocess.run([sys.executable, "-c", code], cwd=REPO_ROOT, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:] or "building a task's configs imported torch"


def test_console_entry_points_are_the_scripts():
    """Every ``[project.scripts]`` entry names a ``main`` in apps/ or tools/, the one its scripts/ file calls."""
    import importlib
    import tomllib

    scripts = tomllib.loads((REPO_ROOT / "pyproject.toml").read_text())["project"]["scripts"]
    assert scripts
    for name, target in scripts.items():
        module, func = target.split(":")
        assert module.startswith(("hopnewton.apps.", "hopnewton.tools.")), name
        assert callable(getattr(importlib.import_module(module), func)), name
        script = REPO_ROOT / "scripts" / f"{name.removeprefix('hopnewton-').replace('-', '_')}.py"
        assert f"from {module} import main" in script.read_text(), name


STUDIES = {str(p.relative_to(REPO_ROOT)): p for p in sorted((REPO_ROOT / "studies").rglob("*.py"))}


@pytest.mark.parametrize("module", MODULES + sorted(STUDIES))
def test_no_module_is_much_over_500_lines(module):
    path = FILES.get(module) or STUDIES[module]
    assert len(path.read_text().splitlines()) <= 520, f"{module}: split it along its seams"
