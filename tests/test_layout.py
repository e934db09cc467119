"""The orchestrator's layout by phase (issue 14): subpackages with a docstring saying what they hold
and what they may import, and no import cycles between modules (function-level imports included)."""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

import pppauv_cosim

PKG = Path(pppauv_cosim.__file__).resolve().parent
SUBPACKAGES = ("setup", "execution", "results", "campaigns", "interop", "fmus")


def _module_name(path: Path) -> str:
    rel = path.relative_to(PKG).with_suffix("")
    parts = [p for p in rel.parts if p != "__init__"]
    return ".".join(["pppauv_cosim", *parts])


def _imports(path: Path) -> set[str]:
    """Modules of this package that ``path`` imports anywhere (top level or inside functions)."""
    mod = _module_name(path)
    pkg = mod if path.name == "__init__.py" else mod.rpartition(".")[0]
    out = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = pkg.split(".")
                base = base[:len(base) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if not target.startswith("pppauv_cosim"):
                continue
            for alias in node.names:       # `from . import x` imports a submodule x
                out.add(f"{target}.{alias.name}")
            out.add(target)
        elif isinstance(node, ast.Import):
            out.update(a.name for a in node.names if a.name.startswith("pppauv_cosim"))
    return out


def _graph():
    files = {_module_name(p): p for p in PKG.rglob("*.py") if "fmu_src" not in p.parts}
    graph = {}
    for name, path in files.items():
        deps = set()
        for t in _imports(path):
            while t and t not in files:        # `from .x import name` -> module .x
                t = t.rpartition(".")[0]
            # a parent package's __init__ runs before its children anyway: not an edge
            if t and t != name and not name.startswith(t + ".") and t != "pppauv_cosim":
                deps.add(t)
        graph[name] = deps
    return graph


def test_every_subpackage_says_what_it_holds_and_may_import():
    for sub in SUBPACKAGES:
        doc = (PKG / sub / "__init__.py").read_text(encoding="utf-8")
        tree = ast.parse(doc)
        text = ast.get_docstring(tree) or ""
        assert "May import" in text, f"{sub}/__init__.py: docstring lacks 'May import'"


def test_no_import_cycles():
    graph = _graph()
    assert "pppauv_cosim.execution.master" in graph and "pppauv_cosim.campaigns.engine" in graph
    state, stack, cycles = {}, [], []

    def visit(n):
        state[n] = 1
        stack.append(n)
        for d in sorted(graph.get(n, ())):
            if state.get(d) == 1:
                cycles.append(stack[stack.index(d):] + [d])
            elif d not in state:
                visit(d)
        stack.pop()
        state[n] = 2

    for n in sorted(graph):
        if n not in state:
            visit(n)
    assert not cycles, "import cycles: " + "; ".join(" -> ".join(c) for c in cycles)


@pytest.mark.parametrize("sub", SUBPACKAGES)
def test_no_module_is_two_jobs(sub):
    """A file past ~800 lines usually holds two jobs (developers' guide)."""
    for p in (PKG / sub).glob("*.py"):
        n = len(p.read_text(encoding="utf-8").splitlines())
        assert n <= 1000, f"{p.relative_to(PKG)} has {n} lines"
