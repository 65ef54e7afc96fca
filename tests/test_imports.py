"""The import graph of the code packages has no circle, and the CLI entry point works.

The graph is read from the source with ``ast`` (nothing is imported): every ``import`` and
``from ... import`` anywhere in a module, function-level ones included, is an edge to the
innermost module of ``cotograsp_gym`` (with ``planners/`` and ``benchmarks/``, installed as
``cotograsp_gym.planners`` and ``cotograsp_gym.benchmarks``) it names. A circle is a strongly
connected component of more than one module (or a module importing itself).
"""

from __future__ import annotations

import ast
import re
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
# installed package name -> its folder in the repository (setup.py)
PACKAGES = {"cotograsp_gym": "cotograsp_gym", "cotograsp_gym.planners": "planners",
            "cotograsp_gym.benchmarks": "benchmarks"}
GENERIC_NAMES = ("planners", "benchmarks", "hands", "objects")


def module_files(root: Path = REPO, packages=PACKAGES) -> dict[str, Path]:
    """Dotted module name -> source file, for every .py file of ``packages`` (name -> folder)."""
    out = {}
    for package, folder in packages.items():
        for path in sorted((root / folder).rglob("*.py")):
            parts = [package, *path.relative_to(root / folder).with_suffix("").parts]
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = path
    return out


def layer(module: str) -> str:
    """``cli``, ``benchmarks``, ``planners`` or ``core`` (the rest of cotograsp_gym).

    ``cotograsp_gym.__main__`` is the command line over everything (its ``score`` sub-command
    is ``benchmarks/score.py``); no module imports it."""
    if module == "cotograsp_gym.__main__":
        return "cli"
    for name in ("benchmarks", "planners"):
        if module == f"cotograsp_gym.{name}" or module.startswith(f"cotograsp_gym.{name}."):
            return name
    return "core"


def imported_names(module: str, path: Path) -> set[str]:
    """Every dotted name ``module`` imports (``from a import b`` gives ``a`` and ``a.b``)."""
    names = set()
    package = module.split(".") if path.name == "__init__.py" else module.split(".")[:-1]
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - node.level + 1]
                source = ".".join(base + ([node.module] if node.module else []))
            else:
                source = node.module or ""
            names.add(source)
            names.update(f"{source}.{alias.name}" for alias in node.names)
    return names


def import_graph(modules: dict[str, Path]) -> dict[str, set[str]]:
    """Module -> the modules of ``modules`` it imports (each name cut to its innermost module)."""
    graph = {}
    for module, path in modules.items():
        edges = set()
        for name in imported_names(module, path):
            while name and name not in modules:
                name = name.rpartition(".")[0]
            if name:
                edges.add(name)
        graph[module] = edges
    return graph


def circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with a circle (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1 or v in graph[v]:
                found.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def test_the_circle_finder_finds_a_circle_through_a_function_level_import(tmp_path):
    (tmp_path / "pkg").mkdir()
    (tmp_path / "pkg" / "__init__.py").write_text("")
    (tmp_path / "pkg" / "a.py").write_text("from pkg.b import f\n")
    (tmp_path / "pkg" / "b.py").write_text("def f():\n    from . import a\n")
    (tmp_path / "pkg" / "c.py").write_text("import pkg.a\n")
    graph = import_graph(module_files(tmp_path, {"pkg": "pkg"}))
    assert graph["pkg.b"] == {"pkg", "pkg.a"}
    assert circles(graph) == [["pkg.a", "pkg.b"]]


def test_no_import_circle_in_the_code_packages():
    modules = module_files()
    assert {"cotograsp_gym.hands", "cotograsp_gym.planners.cotograsp.train", "cotograsp_gym.benchmarks.run"} <= set(modules)
    assert circles(import_graph(modules)) == []


def test_nothing_below_imports_upward():
    """The core imports neither planners nor benchmarks; planners never benchmarks."""
    graph = import_graph(module_files())
    order = {"core": 0, "planners": 1, "benchmarks": 2, "cli": 3}
    upward = [(m, d) for m, deps in graph.items() for d in deps if order[layer(d)] > order[layer(m)]]
    assert upward == []
    assert [m for m, deps in graph.items() if "cotograsp_gym.__main__" in deps] == []
    # nor names them in a string (a Gymnasium entry point is "module:Class", which no import sees)
    strings = [(m, path.name) for m, path in module_files().items() if layer(m) == "core"
               and re.search(r"[\"']cotograsp_gym\.(planners|benchmarks)[.:]", path.read_text())]
    assert strings == []


def test_the_layer_check_sees_an_upward_import(tmp_path):
    (tmp_path / "core").mkdir()
    (tmp_path / "core" / "a.py").write_text("from cotograsp_gym.planners.base import Planner\n")
    graph = import_graph({**module_files(), "cotograsp_gym.sim.a": tmp_path / "core" / "a.py"})
    assert "cotograsp_gym.planners.base" in graph["cotograsp_gym.sim.a"]
    assert layer("cotograsp_gym.sim.a") == "core" and layer("cotograsp_gym.planners.base") == "planners"


def test_no_generic_top_level_name_is_installed(tmp_path):
    """``pip install`` puts only ``cotograsp_gym`` on the path: a user's own ``planners`` or
    ``objects`` module neither shadows ours nor is shadowed (run outside the repository, so its
    folders are not on ``sys.path``)."""
    code = ("import importlib.util, sys; sys.path = [p for p in sys.path if p not in ('', '.')]; "
            f"print([n for n in {GENERIC_NAMES!r} if importlib.util.find_spec(n) is not None])")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"
    # and the folders are there under our name
    code = ("import importlib.util; print(all(importlib.util.find_spec(n) is not None for n in "
            "('cotograsp_gym.planners.rl', 'cotograsp_gym.benchmarks.run', 'cotograsp_gym.hands.assets', "
            "'cotograsp_gym.objects.catalog')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path)
    assert out.stdout.strip() == "True", out.stderr


@pytest.mark.parametrize("args, expected", [(["hands", "list"], "shadow:"), (["objects", "list"], "default-quick")])
def test_command_line_entry_point(args, expected):
    out = subprocess.run([sys.executable, "-m", "cotograsp_gym", *args], capture_output=True, text=True, cwd=REPO)
    assert out.returncode == 0, out.stderr
    assert expected in out.stdout


def test_command_line_without_a_command_says_how():
    out = subprocess.run([sys.executable, "-m", "cotograsp_gym"], capture_output=True, text=True, cwd=REPO)
    assert out.returncode == 2 and "hands,objects" in out.stderr
