"""Packaging: a non-editable install carries every package and the presets."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

try:
    import tomllib
except ModuleNotFoundError:  # pragma: no cover
    import tomli as tomllib

ROOT = Path(__file__).resolve().parents[1]


def test_every_package_is_listed_in_pyproject():
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())
    listed = set(config["tool"]["setuptools"]["packages"])
    found = {
        ".".join(p.parent.relative_to(ROOT).parts)
        for top in ("app", "controllers", "plants", "presets")
        for p in (ROOT / top).rglob("__init__.py")
    }
    assert found == listed


def test_console_script_and_module_agree():
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert config["project"]["scripts"]["psmc-tuner"] == "app.cli:main"
    out = subprocess.run(
        [sys.executable, "-m", "app", "--help"], capture_output=True, text=True, timeout=60
    )
    assert out.returncode == 0
    for command in ("serve", "experiment", "bench", "preset"):
        assert command in out.stdout


def test_cli_unknown_experiment_is_one_line():
    out = subprocess.run(
        [sys.executable, "-m", "app", "experiment", "exp9"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 2
    assert "choose one of exp1, exp2, exp3, exp4" in out.stderr
    assert "Traceback" not in out.stderr
