"""Imports go at the module's top, except where slow or optional (docs/design.md, *Imports*).

An import inside a function is allowed only if what it imports pulls in (at its top level,
transitively) a module of ``SLOW`` that the enclosing module does not already pull in at its
own top level: keeping it lazy then saves that cost for whoever imports the enclosing module
(``psmc-tuner --help`` loads no numpy, ``preset check`` of a 1-DOF preset no pinocchio, the
server no matplotlib until a figure is drawn). Every other import inside a function, first
party, third party or standard library, belongs at the module's top.

In ``tests/`` the rule is simpler (below): every first-party import at the top, bar a short
allow-list.

"Pulls in" is read statically from the import graph (``ast``, no import is run): the
module-level imports of a module (also in its class bodies and module-level ``if``/``try``, not
under ``if TYPE_CHECKING:``), those of the packages above it (importing ``app.run.loop`` runs
``app/__init__.py`` and ``app/run/__init__.py``), and so on through every first-party module
reached. ``from pkg import name`` counts as importing ``pkg.name`` too (``from matplotlib import
pyplot``).
"""

from __future__ import annotations

import ast
import os
import subprocess
import sys
from pathlib import Path

from test_import_cycles import import_source

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("controllers", "plants", "app", "psmc_tuner")

#: Modules not ours (third-party, and two of the standard library) that are slow to import or
#: optional. Figures: the cumulative time of ``python -X importtime -c "import numpy; import X"``
#: (numpy already loaded, so its own cost is not counted again), on the 2-core development
#: machine; a module is listed at >= ~100 ms, or below where moving it up slowed a quick command
#: (the last three). An entry also covers its submodules unless they have their own entry.
SLOW = {
    "numpy": "230 ms; ``psmc-tuner --help`` loads none of it",
    "scipy.linalg": "200 ms",
    "scipy.optimize": "500 ms",
    "scipy.stats": "1.5 s",
    "pinocchio": "80-300 ms, and the robot models it loads",
    "example_robot_data": "140 ms",
    "hppfcl": "100 ms (coal's old name; optional, for the robot files' collision meshes)",
    "coal": "optional: the collision library of pinocchio 3",
    "trimesh": "690 ms",
    "numba": "230 ms, plus loading the cached kernels",
    "viser": "190 ms",
    "rerun": "340 ms",
    "pyarrow": "45-70 ms: rerun's arrow library; app.traces loads it only when it logs",
    "rerun_cli": "optional: the viewer binary rerun spawns",
    "matplotlib": "100 ms",
    "matplotlib.figure": "310 ms",
    "matplotlib.pyplot": "460 ms",
    "matplotlib.backends": "360 ms (backend_agg)",
    "optuna": "130 ms",
    "control": "1.5 s (python-control; it loads scipy.signal)",
    "dask": "optional (the ``cluster`` extra); 130 ms",
    "distributed": "optional (the ``cluster`` extra); 250 ms",
    "pink": "optional (the ``test`` extra): the reference IK the task tests compare with; 360 ms",
    "playwright": "optional (the ``test`` extra): the browser tests",
    "resource": "optional: standard library on Unix only (the bench's CPU seconds)",
    # below 100 ms, kept lazy because a quick command would load them for nothing: at the top
    # of app.run.loop and app.io.preset_files, the two made ``psmc-tuner preset check
    # exp1-pole`` take 0.21 s instead of 0.14
    "tqdm": "40 ms (with the importlib.metadata it reads): app.run.loop's progress bar",
    "yaml": "10 ms: only the YAML and JSON exports (app.io.export) need it",
    "urllib.request": "20 ms (standard library): app.traces' viewer probe; at the top of "
                      "app.experiments.common it made ``map --help`` 28 ms slower",
}


def _module_name(path: Path, root: Path) -> str:
    parts = path.relative_to(root).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def modules(root: Path = ROOT, packages: tuple[str, ...] = PACKAGES) -> dict[str, Path]:
    return {_module_name(p, root): p
            for pkg in packages for p in sorted((root / pkg).rglob("*.py"))}


def _targets(node: ast.Import | ast.ImportFrom, module: str, is_package: bool) -> list[str]:
    """The full module names an import statement may load (``from a import b``: ``a``, ``a.b``)."""
    if isinstance(node, ast.Import):
        return [alias.name for alias in node.names]
    source = import_source(node, module, is_package)
    return [source] + [f"{source}.{alias.name}" for alias in node.names if alias.name != "*"]


def _is_type_checking(node: ast.AST) -> bool:
    test = getattr(node, "test", None)
    return isinstance(node, ast.If) and (
        (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING")
        or (isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"))


def _imports(tree: ast.AST, module: str, is_package: bool):
    """``(top_level, in_functions)``: the module-level import names, and the import statements
    inside functions (each ``(node, targets)``)."""
    top: list[str] = []
    inside: list[tuple[ast.AST, list[str]]] = []

    def visit(node: ast.AST, in_function: bool) -> None:
        for child in ast.iter_child_nodes(node):
            if _is_type_checking(child):
                continue
            if isinstance(child, (ast.Import, ast.ImportFrom)):
                targets = _targets(child, module, is_package)
                if in_function:
                    inside.append((child, targets))
                else:
                    top.extend(targets)
            visit(child, in_function or isinstance(
                child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)))

    visit(tree, False)
    return top, inside


def _slow(name: str) -> set[str]:
    """The entries of ``SLOW`` that importing the third-party module ``name`` loads."""
    return {entry for entry in SLOW if name == entry or name.startswith(entry + ".")}


class ImportGraph:
    """What each first-party module pulls in at its top level, transitively."""

    def __init__(self, mods: dict[str, Path]):
        self.mods = mods
        self.top: dict[str, list[str]] = {}
        self.inside: dict[str, list[tuple[ast.AST, list[str]]]] = {}
        for name, path in mods.items():
            tree = ast.parse(path.read_text(), str(path))
            self.top[name], self.inside[name] = _imports(tree, name, path.name == "__init__.py")
        self._pulls: dict[str, frozenset[str]] = {}

    def _loaded(self, target: str) -> list[str]:
        """The first-party modules that importing ``target`` runs: the module it names (``from
        pkg.mod import name``: pkg.mod) and the packages above it; none for a third-party one."""
        parts = target.split(".")
        return [m for m in (".".join(parts[: i + 1]) for i in range(len(parts))) if m in self.mods]

    def slow_of(self, targets: list[str]) -> set[str]:
        """The ``SLOW`` entries that importing ``targets`` pulls in: reach every first-party
        module their imports run (a package importing its own submodule is a loop back, which
        the reach stops at), and collect the third-party ones these import at their top."""
        seen: set[str] = set()
        todo = [m for t in targets for m in self._loaded(t)]
        out = {e for t in targets if not self._loaded(t) for e in _slow(t)}
        while todo:
            m = todo.pop()
            if m in seen:
                continue
            seen.add(m)
            for t in self.top[m]:
                loaded = self._loaded(t)
                todo.extend(loaded)
                if not loaded:
                    out |= _slow(t)
        return out

    def pulls(self, module: str) -> frozenset[str]:
        """The ``SLOW`` entries that ``import module`` loads."""
        if module not in self._pulls:
            self._pulls[module] = frozenset(self.slow_of([module]))
        return self._pulls[module]


#: First-party modules that import each of their commands' modules inside the function that
#: runs it, whatever these load: the command line's front, whose own start is the cost to keep.
DISPATCHERS = {
    # ``psmc-tuner --help`` loads argparse only, 40 ms: app.bench at the top (dataclasses, json,
    # platform, inspect) would add 30 ms to every command
    "app.cli": "each subcommand's module is imported when that subcommand runs",
    # the subcommands' own fronts parse their options first: with their imports at the top,
    # ``map --help`` took 0.18 s instead of 0.14, ``robust --help`` 0.20 instead of 0.13, ``log
    # --help`` 0.22 instead of 0.16
    "app.map.cli": "psmc-tuner map",
    "app.robust.cli": "psmc-tuner robust",
    "app.logs.cli": "psmc-tuner log and fit",
    # ``read_log`` reads one format of three: the MCAP reader (mcap, mcap_ros2) and the .rrd
    # one (app.traces) cost 50 ms that a CSV log, and ``log --help``, need not pay
    "app.logs": "each log reader is imported when its format is read",
}


def violations(mods: dict[str, Path], root: Path = ROOT, dispatchers=DISPATCHERS) -> list[str]:
    """One line per import inside a function that the rule does not allow."""
    graph = ImportGraph(mods)
    out = []
    for name, path in sorted(mods.items()):
        if name in dispatchers:
            continue
        already = graph.pulls(name)
        for node, targets in graph.inside[name]:
            saves = graph.slow_of(targets) - already
            if not saves:
                out.append(
                    f"{path.relative_to(root)}:{node.lineno}: `{ast.unparse(node)}` inside a "
                    f"function pulls in nothing slow that {name} does not already load: move it "
                    "to the module's top (or, if it is slow or optional, add it to SLOW in "
                    "tests/test_imports_at_top.py with its cost)")
    return out


def test_imports_inside_functions_only_where_slow_or_optional():
    found = violations(modules())
    assert not found, f"{len(found)} imports belong at the top:\n" + "\n".join(found)


def test_the_rule_catches_a_violation(tmp_path):
    """A lazy import of a light module is caught; a lazy import of a slow one is not, unless the
    module loads it at its top already; a package's own imports run when a submodule is loaded."""
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("from pkg import light\n")
    (pkg / "light.py").write_text("import json\n\n\ndef f():\n    return json\n")
    (pkg / "heavy.py").write_text("import numpy as np\n")
    (pkg / "heavier.py").write_text("from pkg.heavy import np\n")  # numpy, transitively
    (pkg / "user.py").write_text(
        "def a():\n    from pkg import light\n"        # line 2: light, nothing slow
        "def b():\n    from pkg.heavier import np\n"   # line 4: slow: allowed
        "def c():\n    import json\n"                  # line 6: standard library
        "def d():\n    from matplotlib import pyplot\n"  # line 8: slow: allowed
        "class K:\n    def e(self):\n        import viser\n"  # line 11: allowed
    )
    (pkg / "user_np.py").write_text(
        "import numpy\n\n\ndef a():\n    from pkg.heavier import np\n")  # line 5: loaded already
    (pkg / "cold.py").write_text(
        "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    import numpy\n\n\n"
        "def a():\n    import numpy\n")  # line 7: TYPE_CHECKING does not load it: allowed
    (pkg / "cli.py").write_text("def main():\n    from pkg import light\n")  # not checked
    mods = modules(tmp_path, ("pkg",))
    graph = ImportGraph(mods)
    assert graph.pulls("pkg.heavier") == {"numpy"}
    assert graph.pulls("pkg.light") == set() and graph.pulls("pkg.user") == set()
    assert graph.slow_of(["matplotlib.pyplot"]) == {"matplotlib", "matplotlib.pyplot"}
    found = violations(mods, tmp_path, dispatchers={"pkg.cli"})
    assert [line.split(":")[:2] for line in found] == [
        ["pkg/user.py", "2"], ["pkg/user.py", "6"], ["pkg/user_np.py", "5"]], found
    assert "move it to the module's top" in found[0]
    assert ["pkg/cli.py", "2"] in [line.split(":")[:2] for line in violations(mods, tmp_path, {})]


def _loaded_by(*argv: str) -> set[str]:
    """The ``SLOW`` entries loaded by ``python -m app ARGV`` (run to its end, in a subprocess)."""
    code = ("import runpy, sys\nsys.argv = ['psmc-tuner', *sys.argv[1:]]\ntry:\n"
            "    runpy.run_module('app', run_name='__main__')\nexcept SystemExit:\n    pass\n"
            "sys.stdout = sys.__stdout__\nprint('\\n' + ' '.join(sorted(sys.modules)))")
    out = subprocess.run([sys.executable, "-c", code, *argv], capture_output=True, text=True,
                         cwd=ROOT, env={**os.environ, "PYTHONPATH": str(ROOT)}, timeout=120)
    assert out.returncode == 0, out.stderr
    return {e for name in out.stdout.splitlines()[-1].split() for e in _slow(name)}


def test_the_quick_commands_stay_light():
    """What the lazy imports are for: the help loads nothing of SLOW, and checking a 1-DOF preset
    loads numpy (the gains' arrays) but no robot model, compiler, viewer or plot."""
    assert _loaded_by("--help") == set()
    assert _loaded_by("preset", "check", "exp1-pole") == {"numpy"}


# ------------------------------------------------------------------------------------ tests/
# In the tests, import time does not matter: pytest imports every test module when it collects
# them. So every first-party import (the packages, and the helper modules beside this file,
# ``from browser_util import ...``) goes at the test module's top, and the exceptions are only
# a test that checks what an import itself does (it reloads a module, sets an environment
# variable before importing, or looks at what an import loads) or a first-party module that
# loads an optional dependency at its top (imported after ``pytest.importorskip``). Code run in a
# subprocess is a string, not seen here.

TESTS = ROOT / "tests"

#: ``"file.py:function"`` -> why that test function imports first-party code inside itself:
#: (a) it checks the import's own behaviour or a module's state at import, (b) the module
#: imported loads an optional dependency. None needs it today; keep the list short.
TESTS_ALLOWED: dict[str, str] = {}


def _first_party_of_tests(tests: Path, packages: tuple[str, ...]) -> set[str]:
    return set(packages) | {p.stem for p in tests.glob("*.py")}


def _in_function_imports(tree: ast.AST):
    """``(node, qualified name of the enclosing function)`` for each import inside a function
    (not under ``if TYPE_CHECKING:``)."""
    out = []

    def visit(node: ast.AST, scope: tuple[str, ...], in_function: bool) -> None:
        for child in ast.iter_child_nodes(node):
            if _is_type_checking(child):
                continue
            if isinstance(child, (ast.Import, ast.ImportFrom)) and in_function:
                out.append((child, ".".join(scope)))
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                visit(child, scope + (child.name,),
                      in_function or not isinstance(child, ast.ClassDef))
            elif isinstance(child, ast.Lambda):
                visit(child, scope + ("<lambda>",), True)
            else:
                visit(child, scope, in_function)

    visit(tree, (), False)
    return out


def _roots(node: ast.Import | ast.ImportFrom) -> list[str]:
    """The top-level names an import statement loads from."""
    if isinstance(node, ast.Import):
        return [alias.name.split(".")[0] for alias in node.names]
    return [(node.module or "").split(".")[0]]


def violations_in_tests(tests: Path = TESTS, packages: tuple[str, ...] = PACKAGES,
                        allowed: dict[str, str] = TESTS_ALLOWED) -> tuple[list[str], list[str]]:
    """``(violations, stale)``: one line per first-party import inside a test function that is
    not allowed, and the entries of ``allowed`` that name no such import (any more)."""
    ours = _first_party_of_tests(tests, packages)
    out, used = [], set()
    for path in sorted(tests.glob("*.py")):
        for node, function in _in_function_imports(ast.parse(path.read_text(), str(path))):
            if not any(r in ours for r in _roots(node)):
                continue
            key = f"{path.name}:{function}"
            if key in allowed:
                used.add(key)
                continue
            out.append(f"{path.relative_to(tests.parent)}:{node.lineno}: `{ast.unparse(node)}` "
                       f"inside {function}: move it to the module's top (or, if the test checks "
                       "what the import does, add it to TESTS_ALLOWED in "
                       "tests/test_imports_at_top.py with the reason)")
    return out, sorted(set(allowed) - used)


def test_first_party_imports_of_the_tests_are_at_the_top():
    found, stale = violations_in_tests()
    assert not found, f"{len(found)} imports belong at the top:\n" + "\n".join(found)
    assert not stale, f"TESTS_ALLOWED names no in-function import at {stale}"


def test_the_tests_rule_catches_a_violation(tmp_path):
    """A first-party import (a package of ours, or a helper beside the tests) inside a test,
    a fixture or a helper class's method is caught with its file and line; one at the top, a
    third-party or standard-library one, one under TYPE_CHECKING and an allowed function's are
    not; an allowed entry that names no such import is stale."""
    (tmp_path / "helper_util.py").write_text("import json\n")
    (tmp_path / "test_a.py").write_text(
        "import pkg\nfrom helper_util import json\n\n\n"
        "def test_x():\n    from pkg import mod\n"            # line 6: caught
        "def test_y():\n    import numpy, os\n"              # line 8: not ours
        "def test_z():\n    from helper_util import json\n"  # line 10: a helper: caught
        "class K:\n    def m(self):\n        import pkg.sub\n"  # line 13: caught
        "def fix():\n    def inner():\n        import pkg\n"     # line 16: caught
        "def allowed():\n    import pkg\n"                      # line 18: allowed
        "from typing import TYPE_CHECKING\n"
        "def typed():\n    if TYPE_CHECKING:\n        import pkg\n")  # line 22: not loaded
    allowed = {"test_a.py:allowed": "(a)", "test_a.py:test_y": "(a)"}
    found, stale = violations_in_tests(tmp_path, ("pkg",), allowed)
    where = [line.split(": ")[0] for line in found]
    assert where == [f"{tmp_path.name}/test_a.py:{n}" for n in (6, 10, 13, 16)], found
    assert "inside K.m" in found[2] and "inside fix.inner" in found[3]
    assert "move it to the module's top" in found[0]
    assert stale == ["test_a.py:test_y"]
    assert violations_in_tests(tmp_path, ("pkg",), {})[0][-1].startswith(
        f"{tmp_path.name}/test_a.py:18:")
