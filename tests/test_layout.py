"""The layering of the code: no import cycle between modules, nor between the packages
(model, controllers, link, service, offline, harness, cli, plant_sim, bridge).

Every ``.py`` of ``auv_hil``, ``plant_sim`` and ``bridge`` is parsed with ``ast`` (nothing is
imported); every ``import`` / ``from ... import`` anywhere in it (at module level, inside
functions, under ``if``/``try``) is resolved, relative ones against the importing module's
package, to the project module it loads. ``from pkg import name`` loads ``pkg.name`` when that is
a module, else ``pkg`` itself (its ``__init__``). The parents Python imports on the way
(``pkg`` for ``pkg.mod``) are not edges: they are initialised before the child, so a submodule
importing a sibling does not depend on its package's ``__init__`` -- only an explicit
``from pkg import name_defined_in_init`` (or ``import pkg``) does.

``auv_hil/__init__.py`` and ``auv_hil/errors.py`` are the base layer: anything may import them,
and they import nothing of the project.
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
TOP = ("auv_hil", "plant_sim", "bridge")
BASE = frozenset({"auv_hil", "auv_hil.errors"})
LAYERS = ("auv_hil.model", "auv_hil.sim", "auv_hil.controllers", "auv_hil.link", "auv_hil.service",
          "auv_hil.offline", "auv_hil.harness", "auv_hil.cli", "plant_sim", "bridge")

Edge = tuple[str, str, str]   # importer, imported, "path:line"


def _modules() -> dict[str, Path]:
    """Dotted name -> file, for every module and package of the project."""
    out: dict[str, Path] = {}
    for top in TOP:
        for path in sorted((ROOT / top).rglob("*.py")):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            out[".".join(parts)] = path
    return out


def _is_package(path: Path) -> bool:
    return path.name == "__init__.py"


def _resolve(name: str, mods: dict[str, Path]) -> str | None:
    """The project module ``name`` denotes, or None if it is not one of ours."""
    return name if name in mods else None


def _edges(mods: dict[str, Path]) -> list[Edge]:
    edges: list[Edge] = []
    for mod, path in mods.items():
        tree = ast.parse(path.read_text(), filename=str(path))
        where = path.relative_to(ROOT)
        # the package relative imports start from: the module's own if it is a package
        pkg = mod if _is_package(path) else mod.rpartition(".")[0]
        for node in ast.walk(tree):
            targets: list[str] = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base_parts = pkg.split(".")
                    if node.level - 1 > len(base_parts) - 1:
                        pytest.fail(f"{where}:{node.lineno}: relative import beyond the top "
                                    "package")
                    base = ".".join(base_parts[:len(base_parts) - (node.level - 1)])
                    src = f"{base}.{node.module}" if node.module else base
                else:
                    src = node.module or ""
                for a in node.names:
                    sub = f"{src}.{a.name}"
                    # a submodule if there is one by that name, else a name from src itself
                    targets.append(sub if a.name != "*" and sub in mods else src)
            for t in targets:
                r = _resolve(t, mods)
                if r is None and t.split(".")[0] in TOP:
                    pytest.fail(f"{where}:{node.lineno}: imports {t!r}, which is no module of "
                                "the project")
                if r is not None and r != mod:
                    edges.append((mod, r, f"{where}:{node.lineno}"))
    return edges


def _find_cycle(graph: dict[str, dict[str, str]]) -> list[str] | None:
    """One cycle of ``graph`` (node -> {successor: witness}) as [a, b, ..., a], or None."""
    state: dict[str, int] = {}        # 1: on the current path, 2: done
    stack: list[str] = []

    def visit(n: str) -> list[str] | None:
        state[n] = 1
        stack.append(n)
        for m in sorted(graph.get(n, {})):
            if state.get(m) == 1:
                return stack[stack.index(m):] + [m]
            if m not in state and (c := visit(m)) is not None:
                return c
        stack.pop()
        state[n] = 2
        return None

    for n in sorted(graph):
        if n not in state and (c := visit(n)) is not None:
            return c
    return None


def _all_cycles(graph: dict[str, dict[str, str]]) -> list[list[str]]:
    """One cycle per strongly connected component with a cycle (so each tangle is named once)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on: set[str] = set()
    stack: list[str] = []
    sccs: list[set[str]] = []

    def strong(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph.get(v, {}):
            if w not in index:
                strong(w)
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
            sccs.append(comp)

    for v in sorted(graph):
        if v not in index:
            strong(v)
    out = []
    for comp in sccs:
        if len(comp) > 1:
            sub = {n: {m: w for m, w in graph.get(n, {}).items() if m in comp} for n in comp}
            cycle = _find_cycle(sub)
            assert cycle is not None
            out.append(cycle)
    return sorted(out)


def _describe(cycle: list[str], graph: dict[str, dict[str, str]]) -> str:
    return "\n    ".join(f"{a} -> {b}   ({graph[a][b]})" for a, b in zip(cycle, cycle[1:],
                                                                       strict=False))


def _graph(edges: list[Edge], node=None) -> dict[str, dict[str, str]]:
    """node -> {successor: witness}; with ``node`` (module -> group, None: left out) between
    groups, the witness naming the modules."""
    g: dict[str, dict[str, str]] = {}
    for a, b, where in edges:
        na, nb = (a, b) if node is None else (node(a), node(b))
        if na is None or nb is None or na == nb:
            continue
        # witness: the first import (in file order) that makes the edge
        g.setdefault(na, {}).setdefault(nb, where if node is None else f"{a} -> {b} at {where}")
    return g


def _layer(mod: str) -> str | None:
    if mod in BASE:
        return None
    for layer in LAYERS:
        if mod == layer or mod.startswith(layer + "."):
            return layer
    return mod   # not in a layer yet: its own node, so a cycle through it is still seen


LAUNCHERS = ("auv_hil.cli",)
"""The only library code that may import the services: the command line, which runs them
in-process. The harness starts them as processes (``auv-hil plant ...``), which is no import.
Everything else of ``auv_hil`` is the ground floor the services stand on (the simulator is
``auv_hil.sim``)."""


def _is_launcher(mod: str) -> bool:
    return any(mod == name or mod.startswith(name + ".") for name in LAUNCHERS)


@pytest.fixture(scope="module")
def graph():
    mods = _modules()
    return mods, _edges(mods)


def test_the_walk_sees_the_code(graph):
    mods, edges = graph
    assert {"auv_hil.model.dynamics", "auv_hil.cli", "plant_sim.service", "bridge.service"} <= set(
        mods)
    imported = {b for _a, b, _w in edges}
    # absolute, relative and function-level imports are all seen somewhere in the tree
    assert "auv_hil.model.dynamics" in imported and "auv_hil.errors" in imported
    assert len(edges) > 100


def test_every_module_is_in_a_layer(graph):
    mods, _ = graph
    loose = sorted(m for m in mods if _layer(m) not in LAYERS and m not in BASE)
    assert not loose, f"modules in no layer (add them to one, or to LAYERS): {loose}"


def test_the_base_layer_imports_nothing_of_the_project(graph):
    _mods, edges = graph
    bad = [f"{a} -> {b} ({w})" for a, b, w in edges if a in BASE and b not in BASE]
    assert not bad, "the base layer must import no other project module:\n  " + "\n  ".join(bad)


def test_no_import_cycle_between_modules(graph):
    _mods, edges = graph
    g = _graph(edges)
    cycles = _all_cycles(g)
    assert not cycles, "import cycles between modules:\n  " + "\n  ".join(
        _describe(c, g) for c in cycles)


def test_no_import_cycle_between_packages(graph):
    _mods, edges = graph
    g = _graph(edges, _layer)
    cycles = _all_cycles(g)
    assert not cycles, "import cycles between packages:\n  " + "\n  ".join(
        _describe(c, g) for c in cycles)


def test_the_library_does_not_import_the_services(graph):
    _mods, edges = graph
    bad = [f"{a} -> {b} ({w})" for a, b, w in edges
           if a.split(".")[0] == "auv_hil" and b.split(".")[0] in ("plant_sim", "bridge")
           and not _is_launcher(a)]
    assert not bad, ("auv_hil imports a service outside the launchers " f"{LAUNCHERS}:\n  "
                     + "\n  ".join(bad))


def test_the_service_rule_sees_an_arrow(tmp_path, monkeypatch):
    """The rule above on a made-up tree: the offline loop importing the plant service fails it,
    the cli importing it does not."""
    files = {"auv_hil/__init__.py": "", "auv_hil/errors.py": "",
             "auv_hil/offline/__init__.py": "", "auv_hil/offline/loop.py": "import plant_sim.p\n",
             "auv_hil/cli/__init__.py": "from plant_sim import p\n",
             "plant_sim/__init__.py": "", "plant_sim/p.py": "", "bridge/__init__.py": ""}
    for name, text in files.items():
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_text(text)
    monkeypatch.setattr(sys.modules[__name__], "ROOT", tmp_path)
    mods = _modules()
    with pytest.raises(AssertionError, match=r"auv_hil.offline.loop -> plant_sim.p"):
        test_the_library_does_not_import_the_services((mods, _edges(mods)))
    files["auv_hil/offline/loop.py"] = ""
    (tmp_path / "auv_hil/offline/loop.py").write_text("")
    mods = _modules()
    test_the_library_does_not_import_the_services((mods, _edges(mods)))


# -- the walker itself, on a made-up tree ----------------------------------------------------------
def test_walker_resolves_relative_and_nested_imports_and_names_a_cycle(tmp_path, monkeypatch):
    files = {
        "auv_hil/__init__.py": "import os\n",
        "auv_hil/errors.py": "",
        "auv_hil/model/__init__.py": "from .a import A\n",
        "auv_hil/model/a.py": "from auv_hil.errors import ConfigError\nA = 1\n",
        "auv_hil/model/b.py": "from . import a\nfrom .. import errors\n",
        "auv_hil/link/__init__.py": "",
        "auv_hil/link/w.py": "def f():\n    from auv_hil.model import A\n",
        "plant_sim/__init__.py": "",
        "plant_sim/p.py": "import auv_hil.link.w\n",
        "bridge/__init__.py": "",
    }
    for name, text in files.items():
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_text(text)
    monkeypatch.setattr(sys.modules[__name__], "ROOT", tmp_path)
    mods = _modules()
    edges = {(a, b) for a, b, _w in _edges(mods)}
    assert ("auv_hil.model", "auv_hil.model.a") in edges
    assert ("auv_hil.model.b", "auv_hil.model.a") in edges      # from . import a: the submodule
    assert ("auv_hil.model.b", "auv_hil.errors") in edges       # from .. import errors
    assert ("auv_hil.link.w", "auv_hil.model") in edges         # inside a function; the __init__
    assert ("plant_sim.p", "auv_hil.link.w") in edges
    # a submodule's implicit import of its own package is no edge: model.a does not need model
    assert ("auv_hil.model.a", "auv_hil.model") not in edges
    assert not _all_cycles(_graph(_edges(mods), _layer))
    # now a real one: model imports link, link imports model
    (tmp_path / "auv_hil/model/c.py").write_text("from auv_hil.link import w\n")
    mods = _modules()
    g = _graph(_edges(mods), _layer)
    cycles = _all_cycles(g)
    assert cycles == [["auv_hil.link", "auv_hil.model", "auv_hil.link"]]
    text = _describe(cycles[0], g)
    assert "auv_hil/model/c.py:1" in text and "auv_hil/link/w.py:2" in text
