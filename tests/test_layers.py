"""The package's import structure: no circle among bevnav's modules (imports inside functions
counted too), and the shared robot layer imports nothing of bevnav above it."""

import ast
import pathlib
import subprocess
import sys

import bevnav

ROOT = pathlib.Path(bevnav.__file__).parent


def module_imports() -> dict[str, set[str]]:
    """bevnav module -> the bevnav modules it imports anywhere in its file."""
    files = {}
    for f in ROOT.rglob("*.py"):
        parts = f.relative_to(ROOT.parent).with_suffix("").parts
        files[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = f
    graph = {m: set() for m in files}
    for m, f in files.items():
        for node in ast.walk(ast.parse(f.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("bevnav"):
                graph[m] |= {t for t in (node.module, *(f"{node.module}.{a.name}" for a in node.names)) if t in files}
            elif isinstance(node, ast.Import):
                graph[m] |= {a.name for a in node.names if a.name in files}
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan)."""
    index, low, stack, on, found = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while not comp or comp[-1] != v:
                comp.append(stack.pop())
                on.discard(comp[-1])
            if len(comp) > 1:
                found.append(sorted(comp))

    for v in graph:
        if v not in index:
            visit(v)
    return found


def test_no_import_circle_among_the_modules():
    graph = module_imports()
    assert "bevnav.train" in graph and "bevnav.evaluate" in graph["bevnav.train"]
    assert cycles(graph) == []
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]  # the finder finds them


def test_the_robot_layer_imports_only_itself_and_the_errors():
    graph = module_imports()
    robot = [m for m in graph if m.startswith("bevnav.robot")]
    assert len(robot) >= 4
    for m in robot:
        assert all(t.startswith("bevnav.robot") or t == "bevnav.errors" for t in graph[m]), (m, graph[m])


def test_the_reproduce_package_loads_neither_torch_nor_numba():
    """A Ray task imports bevnav.reproduce, then sets its threads (WORKER_ENV) before torch and
    numba load: a module-level import of the trainer or the simulator there would undo it."""
    probe = ("import sys, pkgutil, importlib, bevnav.reproduce as r\n"
             "[importlib.import_module(f'bevnav.reproduce.{m.name}') for m in pkgutil.iter_modules(r.__path__)]\n"
             "print(sorted(m for m in ('torch', 'numba', 'gymnasium', 'bevnav.sim') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
