"""No module of ``app/`` or ``plants/`` reads another module's private attributes.

A static check (ast): an attribute access ``x._name`` (not a dunder) is allowed when ``x`` is
``self`` or ``cls``, or when ``_name`` belongs to a class of the same module (assigned as
``self._name`` / ``cls._name`` there, or defined in a class body there). Anything else reaches
into an object of another module; give that module a public name for it instead. The few
accesses that must stay are listed in ``ALLOWED`` with the reason; ``PENDING`` lists the
known ones still to be given a public name.

Imports count too. The unit of privacy for imports is the package: a private name
(``from app.io.preset_fields import _shown``) or a private module (``plants/_x.py``) may be
imported by the modules of its own package, which share it, and by no other.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: (file, attribute) pairs that may stay, each with its reason.
ALLOWED = {
    # numba's own cache API has no public way to find a kernel's cache file or index
    ("plants/numba_cache.py", "_cache_path"),
    ("plants/numba_cache.py", "_load_index"),
    ("plants/numba_cache.py", "_source_stamp"),
    # a namedtuple's public API is spelled with a leading underscore
    ("app/bench/runner.py", "_asdict"),
    # viser has no public API for these: the server's websocket, its input handlers and
    # live connections, a GUI handle's implementation and its scene-message queue
    ("app/server/guard.py", "_websock_server"),
    ("app/server/guard.py", "_incoming_handlers"),
    ("app/server/guard.py", "_connected_clients"),
    ("app/server/guard.py", "_gui_input_handle_from_uuid"),
    ("app/server/guard.py", "_impl"),
    ("app/server/guard.py", "_current_file_upload_states"),
    ("app/server/guard.py", "_live_connections"),
    ("app/server/guard.py", "_background_event_loop"),
    ("app/server/scene.py", "_impl"),
    ("app/server/scene.py", "_queue_scene_message"),
}

#: Accesses known and not yet given a public name: each a debt; none may be added.
PENDING: set[tuple[str, str]] = set()


def own_names(tree: ast.Module) -> set[str]:
    """Attribute names that belong to this module's classes."""
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ClassDef):
            for item in node.body:
                if isinstance(item, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                    names.add(item.name)
                elif isinstance(item, (ast.Assign, ast.AnnAssign)):
                    targets = item.targets if isinstance(item, ast.Assign) else [item.target]
                    names.update(t.id for t in targets if isinstance(t, ast.Name))
        elif (isinstance(node, ast.Attribute) and isinstance(node.ctx, ast.Store)
              and isinstance(node.value, ast.Name) and node.value.id in ("self", "cls")):
            names.add(node.attr)
    return names


def private_accesses(path: Path) -> list[tuple[int, str, str]]:
    """``(line, expression, attribute)`` of each access to another module's private name."""
    tree = ast.parse(path.read_text(), filename=str(path))
    own = own_names(tree)
    found = []
    for node in ast.walk(tree):
        if not isinstance(node, ast.Attribute):
            continue
        name = node.attr
        if not name.startswith("_") or (name.startswith("__") and name.endswith("__")):
            continue
        if isinstance(node.value, ast.Name) and node.value.id in ("self", "cls"):
            continue
        if name in own:
            continue
        found.append((node.lineno, ast.unparse(node), name))
    return found


FIRST_PARTY = ("app", "controllers", "plants", "psmc_tuner")


def _private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def private_imports(path: Path, root: Path = ROOT) -> list[tuple[int, str]]:
    """``(line, import)`` of each import of a private name or a private module from outside
    the package that holds it."""
    module = ".".join(path.relative_to(root).with_suffix("").parts)
    package = module.rpartition(".")[0]
    found = []
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.ImportFrom) and node.module and not node.level:
            targets = [(node.module, a.name) for a in node.names]
        elif isinstance(node, ast.Import):
            targets = [(a.name, None) for a in node.names]
        else:
            continue
        for source, name in targets:
            if source.split(".")[0] not in FIRST_PARTY or source == module:
                continue
            parts = source.split(".")
            # a private module is held by the package it sits in
            holders = [".".join(parts[:i]) for i, part in enumerate(parts) if _private(part)]
            if name is not None and _private(name):  # a private name: by its module's package
                is_package = (root / Path(*parts) / "__init__.py").exists()
                holders.append(source if is_package else source.rpartition(".")[0])
            if any(holder != package for holder in holders):
                found.append((node.lineno, ast.unparse(node)))
    return found


def sources() -> list[Path]:
    return sorted(p for d in ("app", "plants") for p in (ROOT / d).rglob("*.py"))


def test_no_private_access_across_modules():
    bad = []
    for path in sources():
        rel = path.relative_to(ROOT).as_posix()
        for line, expr, name in private_accesses(path):
            if (rel, name) not in ALLOWED | PENDING:
                bad.append(f"{rel}:{line}: {expr}")
    assert not bad, "private attributes of another module's objects:\n" + "\n".join(bad)


def test_no_private_name_imported_across_modules():
    bad = [f"{path.relative_to(ROOT).as_posix()}:{line}: {text}"
           for path in sources() for line, text in private_imports(path)]
    assert not bad, "private names of another module imported:\n" + "\n".join(bad)


def test_check_finds_a_private_import(tmp_path):
    """A private name or module imported from another package is found; one shared inside
    its own package, and a public name, are not."""
    pkg = tmp_path / "plants"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    src = pkg / "m.py"
    src.write_text(
        "from plants import _cache\n"
        "from plants._cache import stamp\n"
        "from app.run.loop import Lane, _start\n"
        "import app._secret.x\n"
        "from plants.arm import _row\n"
    )
    assert [line for line, _ in private_imports(src, tmp_path)] == [3, 4]


def test_check_finds_an_access(tmp_path):
    """The check itself: a foreign ``obj._x`` is found; ``self._x``, a dunder and a name of
    this module's own class are not."""
    src = tmp_path / "m.py"
    src.write_text(
        "class A:\n"
        "    def __init__(self):\n"
        "        self._mine = 1\n"
        "    def f(self, other, arm):\n"
        "        return self._mine, other._mine, other.__class__, arm._X\n"
    )
    assert [(e, n) for _, e, n in private_accesses(src)] == [("arm._X", "_X")]


def test_allowed_entries_are_used():
    """Every exception is still needed (a stale entry hides nothing, but misleads)."""
    used = set()
    for path in sources():
        rel = path.relative_to(ROOT).as_posix()
        used.update((rel, name) for _, _, name in private_accesses(path))
    stale = (ALLOWED | PENDING) - used
    assert not stale, f"unused entries: {sorted(stale)}"
