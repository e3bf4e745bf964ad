"""No import circle in ``swarm_env/`` or ``baselines/``.

The graph is read from the source (``ast``), not from a run: every ``import`` and ``from
... import`` counts, at module level and inside functions alike (a lazy import is an edge
too), relative or absolute. ``from pkg import name`` is an edge to ``pkg.name`` where that
is a module of the package, else to ``pkg`` itself (``from swarm_env import SwarmConfig``
depends on ``swarm_env/__init__.py``; ``from . import kernel`` on ``kernel``). Set
``SWARM_IMPORTS_ROOT`` to check another checkout.
"""

from __future__ import annotations

import ast
import os
from pathlib import Path

PACKAGES = ("swarm_env", "baselines")
ROOT = Path(os.environ.get("SWARM_IMPORTS_ROOT", Path(__file__).resolve().parents[1]))


def modules(root: Path = ROOT) -> dict[str, Path]:
    """Module name -> file, for every ``.py`` of the packages (``pkg/__init__.py`` is ``pkg``)."""
    found = {}
    for pkg in PACKAGES:
        for path in sorted((root / pkg).rglob("*.py")):
            parts = path.relative_to(root).with_suffix("").parts
            found[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return found


def _package_of(name: str, path: Path) -> str:
    return name if path.name == "__init__.py" else name.rpartition(".")[0]


def import_graph(root: Path = ROOT) -> dict[str, set[str]]:
    """Module -> the modules of the packages it imports anywhere in its file."""
    mods = modules(root)
    graph: dict[str, set[str]] = {}
    for name, path in mods.items():
        deps = set()
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                for alias in node.names:  # import a.b.c: a.b.c (its parents are packages on the way)
                    if alias.name in mods:
                        deps.add(alias.name)
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = _package_of(name, path).split(".")
                    base = base[: len(base) - (node.level - 1)]
                    target = ".".join(base + ([node.module] if node.module else []))
                else:
                    target = node.module or ""
                for alias in node.names:
                    sub = f"{target}.{alias.name}"
                    if sub in mods:
                        deps.add(sub)
                    elif target in mods:
                        deps.add(target)
        deps.discard(name)
        graph[name] = deps
    return graph


def components(graph: dict[str, set[str]]) -> list[set[str]]:
    """The strongly connected components of more than one module (each is a circle)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    comps: list[set[str]] = []

    def visit(v: str) -> None:  # Tarjan's algorithm
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = set()
            while True:
                w = stack.pop()
                on.discard(w)
                comp.add(w)
                if w == v:
                    break
            comps.append(comp)

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return sorted((c for c in comps if len(c) > 1), key=min)


def a_cycle(graph: dict[str, set[str]], comp: set[str]) -> list[str]:
    """A shortest cycle through the first module of ``comp``: ``[a, b, ..., a]``."""
    start = min(comp)
    prev: dict[str, str] = {}
    frontier = [start]
    while start not in prev:  # breadth first, within the component
        nxt = []
        for v in frontier:
            for w in sorted(graph[v] & comp):
                if w not in prev:
                    prev[w] = v
                    nxt.append(w)
        frontier = nxt
    back = [prev[start]]
    while back[-1] != start:
        back.append(prev[back[-1]])
    return [*reversed(back), start]


def cycles(graph: dict[str, set[str]]) -> list[str]:
    """One line per circle: a cycle, and every module of its component."""
    return [f"{' -> '.join(a_cycle(graph, c))}   (the circle holds {', '.join(sorted(c))})"
            for c in components(graph)]


def test_the_graph_sees_every_kind_of_import():
    graph = import_graph()
    assert {"swarm_env", "baselines"} <= set(graph) and len(graph) > 30
    assert "swarm_env.kernel" in graph["swarm_env.engine"]  # from . import kernel as K
    assert "swarm_env.config" in graph["swarm_env"]  # from .config import (...)
    assert "swarm_env.params" in graph["baselines._cli"]  # inside a function, absolute


def test_the_cycle_finder_finds_one():
    graph = {"a": {"b"}, "b": {"c", "a"}, "c": {"a"}, "d": {"a"}}
    assert components(graph) == [{"a", "b", "c"}]
    assert a_cycle(graph, {"a", "b", "c"}) == ["a", "b", "a"]
    assert cycles({"a": {"b"}, "b": set()}) == []


def test_no_import_cycle():
    found = cycles(import_graph())
    assert not found, "import cycles:\n" + "\n".join(found)


def test_every_backend_names_functions_that_exist():
    """The registry names its backends' functions as strings: each must resolve (RLlib's
    module imports without ray), and ``--backend`` offers exactly the registry's names."""
    from baselines.backends import BACKENDS, function
    from baselines.train_cli import build_parser

    for backend in BACKENDS.values():
        for what in ("train", "load", "is_run", "finished"):
            spec = getattr(backend, what)
            if spec is not None:
                assert callable(function(spec)), f"{backend.name}.{what} = {spec}"
    choices = next(a.choices for a in build_parser()._actions if a.dest == "backend")
    assert list(choices) == list(BACKENDS)
    assert sum(b.is_run is None for b in BACKENDS.values()) == 1  # the one that takes the rest
