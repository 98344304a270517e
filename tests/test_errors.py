"""One error base: every public error class of ``controllers/``, ``plants/`` and ``app/`` is a
:class:`~controllers.errors.PsmcError`, and keeps the built-in base it had."""

from __future__ import annotations

import ast
import importlib
from pathlib import Path

import pytest

from controllers import GainError, Gains, PsmcError

ROOT = Path(__file__).resolve().parents[1]


def _error_classes() -> list[tuple[str, str]]:
    """``(module, class)`` of every public class in the packages that derives from a built-in
    exception or from another error class (found by parsing, so none is missed by an import)."""
    found = []
    for package in ("controllers", "plants", "app"):
        for path in sorted((ROOT / package).rglob("*.py")):
            module = ".".join(path.relative_to(ROOT).with_suffix("").parts)
            for node in ast.walk(ast.parse(path.read_text(), str(path))):
                if not isinstance(node, ast.ClassDef) or node.name.startswith("_"):
                    continue
                if node.name == "PsmcError":
                    continue  # the base itself
                bases = [ast.unparse(b).split(".")[-1] for b in node.bases]
                if any(b.endswith(("Error", "Exception")) for b in bases):
                    found.append((module, node.name))
    return found


ERRORS = _error_classes()


def test_the_scan_finds_the_errors():
    """The scan sees the errors of each layer (so the test below cannot pass on an empty list)."""
    names = {name for _, name in ERRORS}
    assert {"GainError", "ArmParamError", "PresetError", "SimInputError", "IKParamError",
            "RerunUnavailableError", "DivergedError"} <= names


@pytest.mark.parametrize("module,name", ERRORS, ids=[n for _, n in ERRORS])
def test_every_public_error_derives_from_psmc_error(module, name):
    cls = getattr(importlib.import_module(module), name)
    assert issubclass(cls, PsmcError), f"{module}.{name} does not derive from PsmcError"
    assert issubclass(cls, (ValueError, RuntimeError)), f"{module}.{name} lost its built-in base"


def test_one_except_catches_a_bad_gain():
    """``except PsmcError`` catches a bad gain, and so does the old ``except ValueError``."""
    for caught in (PsmcError, ValueError):
        with pytest.raises(caught, match="F"):
            Gains(K=1.0, B=1.0, L=1.0, M=0.0, H=0.0, J=0.0, F=-1.0)
    assert issubclass(GainError, ValueError)
