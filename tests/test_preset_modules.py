"""The preset modules import in one direction, and none of them reaches the re-exporting
``app.io.presets`` (whose users are everyone else): the order the facade's docstring gives."""

from __future__ import annotations

import ast
import importlib

from test_import_cycles import import_graph, modules

import app.io.presets as facade

#: The preset modules in their import order: each may import only ones before it.
ORDER = ["app.io.preset_fields", "app.io.preset_uncertainty", "app.io.preset_bounds",
         "app.io.preset_schema", "app.io.preset_build", "app.io.preset_files",
         "app.io.preset_robot"]
#: Modules the preset modules import (directly or not) that must not import the facade.
BELOW_THE_FACADE = ORDER + ["app.io.base_joint", "app.io.export", "app.robust.uncertainty"]


def _reach(graph: dict[str, set[str]], start: str) -> set[str]:
    seen: set[str] = set()
    todo = [start]
    while todo:
        for w in graph.get(todo.pop(), ()):
            if w not in seen:
                seen.add(w)
                todo.append(w)
    return seen


def test_each_preset_module_imports_only_the_ones_before_it():
    graph = import_graph(modules())
    assert set(ORDER) <= set(graph)
    for i, name in enumerate(ORDER):
        later = sorted(m for m in _reach(graph, name) if m in ORDER[i:])
        assert not later, f"{name} imports (through others) {later}"


def test_nothing_below_the_facade_imports_it():
    graph = import_graph(modules())
    for name in BELOW_THE_FACADE:
        assert "app.io.presets" not in _reach(graph, name), name


def _defined(path) -> set[str]:
    """The public names a module defines at its top level (not the ones it imports)."""
    names = set()
    for node in ast.parse(path.read_text()).body:
        if isinstance(node, (ast.FunctionDef, ast.ClassDef)):
            names.add(node.name)
        elif isinstance(node, (ast.Assign, ast.AnnAssign)):
            for t in node.targets if isinstance(node, ast.Assign) else [node.target]:
                if isinstance(t, ast.Name):
                    names.add(t.id)
    return {n for n in names if not n.startswith("_")}


def test_the_facade_re_exports_every_public_name():
    paths = modules()
    for name in ORDER:
        mod = importlib.import_module(name)
        defined = _defined(paths[name])
        assert defined, name
        missing = sorted(k for k in defined if getattr(facade, k, None) is not getattr(mod, k))
        assert not missing, f"app.io.presets does not re-export {missing} of {name}"
        assert set(facade.__all__) >= defined
