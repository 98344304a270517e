"""The layout's rules (docs/design.md): ``controllers/`` imports only numpy, ``plants/`` imports
nothing from ``app/`` and from ``controllers/`` only the error base, and holds no control law."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _imports(path: Path) -> set[str]:
    """Top-level module names imported anywhere in ``path`` (also inside functions)."""
    names = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module.split(".")[0])
        elif isinstance(node, ast.ImportFrom) and node.level > 0:
            names.add(".")  # relative imports stay inside the package
    return names


def _modules(package: str) -> list[Path]:
    return sorted((ROOT / package).rglob("*.py"))


STDLIB_OK = {"__future__", "dataclasses", "math", "typing", "warnings", "functools", ".",
             "numbers", "collections", "abc", "enum", "os", "time", "itertools"}


@pytest.mark.parametrize("path", _modules("controllers"), ids=lambda p: p.name)
def test_controllers_import_only_numpy(path):
    foreign = _imports(path) - STDLIB_OK - {"numpy", "controllers"}
    assert not foreign, f"{path.relative_to(ROOT)} imports {sorted(foreign)}"


#: The one module of ``controllers/`` a plant may import: the error base, which holds no law.
PLANTS_MAY_IMPORT = {"controllers.errors"}


def _imported_modules(path: Path) -> set[str]:
    """Full names of the modules imported anywhere in ``path`` (also inside functions)."""
    names = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module)
    return names


def _foreign_modules(path: Path) -> set[str]:
    """Full names of the modules imported from ``controllers`` or ``app`` anywhere in ``path``."""
    return {n for n in _imported_modules(path) if n.split(".")[0] in {"controllers", "app"}}


@pytest.mark.parametrize("path", _modules("plants"), ids=lambda p: p.name)
def test_plants_import_neither_controllers_nor_app(path):
    bad = _foreign_modules(path) - PLANTS_MAY_IMPORT
    assert not bad, f"{path.relative_to(ROOT)} imports {sorted(bad)}"


#: Names of the control laws' state and coefficients (PSMC2's proxy a, σ, τ*, SPID's integral,
#: the virtual object's v_d): none of them belongs in a plant.
CONTROL_LAW_WORDS = ("sigma", "tau_star", "proxy", "psmc", "spid", "admittance", "v_d")


@pytest.mark.parametrize("path", _modules("plants"), ids=lambda p: p.name)
def test_plants_define_no_control_law(path):
    tree = ast.parse(path.read_text(), str(path))
    defined = [n.name.lower() for n in ast.walk(tree)
               if isinstance(n, (ast.FunctionDef, ast.ClassDef))]
    bad = [name for name in defined if any(w in name for w in CONTROL_LAW_WORDS)]
    assert not bad, f"{path.relative_to(ROOT)} defines {bad}"


def test_the_rules_catch_a_violation(tmp_path):
    """The checks above can fail: a module importing app from a plant is seen."""
    bad = tmp_path / "bad.py"
    bad.write_text("def f():\n    from app.run import arm_lanes\n\nimport controllers.psmc2\n")
    assert {"app", "controllers"} <= _imports(bad)
    assert _foreign_modules(bad) - PLANTS_MAY_IMPORT == {"app.run", "controllers.psmc2"}
    ok = tmp_path / "ok.py"
    ok.write_text("from controllers.errors import PsmcError\n")
    assert _foreign_modules(ok) - PLANTS_MAY_IMPORT == set()


#: ``app/sim/`` is the headless simulation: the web app draws it, it knows nothing of the web app.
SIM_MUST_NOT_IMPORT = ("viser", "app.server")


def _forbidden_for_sim(path: Path) -> set[str]:
    return {n for n in _imported_modules(path)
            if any(n == bad or n.startswith(bad + ".") for bad in SIM_MUST_NOT_IMPORT)}


@pytest.mark.parametrize("path", _modules("app/sim"), ids=lambda p: p.name)
def test_sim_imports_neither_viser_nor_the_server(path):
    bad = _forbidden_for_sim(path)
    assert not bad, f"{path.relative_to(ROOT)} imports {sorted(bad)}"


def test_the_sim_rule_catches_a_violation(tmp_path):
    bad = tmp_path / "bad.py"
    bad.write_text("import viser\n\ndef f():\n    from app.server.panel import Panel\n")
    assert _forbidden_for_sim(bad) == {"viser", "app.server.panel"}
    ok = tmp_path / "ok.py"
    ok.write_text("from app.run.loop import Lane\nimport app.serverless\n")
    assert _forbidden_for_sim(ok) == set()
