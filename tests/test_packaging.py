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
        for top in ("app", "controllers", "plants", "presets", "psmc_tuner")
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


# -- pyproject.toml against requirements-py311.lock (.ci/lockcheck.py) ------------------------


def _lockcheck():
    import importlib.util

    spec = importlib.util.spec_from_file_location("lockcheck", ROOT / ".ci" / "lockcheck.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


PYPROJECT_TEXT = (ROOT / "pyproject.toml").read_text()
LOCK_TEXT = (ROOT / "requirements-py311.lock").read_text()


def test_lock_agrees_with_pyproject():
    assert _lockcheck().check_pyproject(PYPROJECT_TEXT, LOCK_TEXT) == []


def test_every_requirement_has_an_upper_bound_and_the_cluster_and_test_extras_are_locked():
    config = tomllib.loads(PYPROJECT_TEXT)["project"]
    groups = {"runtime": config["dependencies"], **config["optional-dependencies"]}
    assert {"test", "dev", "cluster"} <= set(groups)
    lock = LOCK_TEXT.lower()
    for group, reqs in groups.items():
        for spec in reqs:
            assert "<" in spec or "==" in spec, f"{spec} ({group}) has no upper bound"
    for name in ("rerun-sdk==0.46.", "dask==", "distributed==", "pin-pink==", "pytest==", "uv=="):
        assert f"\n{name}" in lock, name


def _pyproject_with(text, group, old, new):
    assert old in text, (group, old)
    return text.replace(old, new, 1)


def test_lockcheck_finds_a_requirement_missing_from_the_lock():
    bad = _pyproject_with(PYPROJECT_TEXT, "runtime", '"tqdm>=4.60,<5",',
                          '"tqdm>=4.60,<5",\n    "requests-oauthlib>=1,<3",')
    problems = _lockcheck().check_pyproject(bad, LOCK_TEXT)
    assert any("requests-oauthlib" in p and "not in the lock" in p for p in problems), problems
    assert problems[-1] == "refresh the lock: bash .ci/lock"


def test_lockcheck_finds_a_pin_outside_the_range():
    bad = _pyproject_with(PYPROJECT_TEXT, "runtime", '"rerun-sdk>=0.46,<0.47"',
                          '"rerun-sdk>=0.41,<0.42"')
    problems = _lockcheck().check_pyproject(bad, LOCK_TEXT)
    assert any("rerun-sdk==0.46" in p and "outside" in p for p in problems), problems


def test_lockcheck_finds_a_lock_entry_that_pyproject_dropped_and_a_missing_bound():
    bad = _pyproject_with(PYPROJECT_TEXT, "test", '"hypothesis>=6.80,<7", ', "")
    bad = _pyproject_with(bad, "runtime", '"tqdm>=4.60,<5"', '"tqdm>=4.60"')
    problems = _lockcheck().check_pyproject(bad, LOCK_TEXT)
    assert any("hypothesis" in p and "no longer asks" in p for p in problems), problems
    assert any("tqdm>=4.60" in p and "no upper bound" in p for p in problems), problems


def test_lockcheck_finds_an_unpinned_or_orphaned_lock_line():
    bad = LOCK_TEXT.replace("\ntqdm==", "\ntqdm>=", 1)
    problems = _lockcheck().check_pyproject(PYPROJECT_TEXT, bad)
    assert any("not pinned" in p and "tqdm" in p for p in problems), problems
    start = LOCK_TEXT.index("\ndistributed==") + 1  # tblib and others are there for it
    end = LOCK_TEXT.index("\n", LOCK_TEXT.index("# via", start)) + 1
    problems = _lockcheck().check_pyproject(PYPROJECT_TEXT, LOCK_TEXT[:start] + LOCK_TEXT[end:])
    assert any("for distributed, not in the lock" in p for p in problems), problems


def test_lockcheck_of_the_installed_environment_finds_unlocked_and_other_versions():
    import pytest as installed

    check = _lockcheck().check_installed
    start = LOCK_TEXT.index("\npytest==") + 1
    end = LOCK_TEXT.index("\n", start) + 1
    problems = check(LOCK_TEXT[:start] + LOCK_TEXT[end:])
    assert f"pytest {installed.__version__} is installed but not in the lock" in problems
    problems = check(LOCK_TEXT[:start] + "pytest==0.0.1\n" + LOCK_TEXT[end:])
    assert f"pytest {installed.__version__} is installed, the lock pins 0.0.1" in problems


def test_setup_installs_from_the_lock_and_ci_runs_the_readme_command():
    setup = (ROOT / ".ci" / "setup").read_text()
    assert 'lock=requirements-py311.lock' in setup and '-c "$lock"' in setup
    assert '".[test,dev,cluster]"' in setup
    assert ".ci/lockcheck.py installed" in setup
    assert "psmc-tuner warm" in setup
    readme = (ROOT / "README.md").read_text()
    test_cmd = "bash .ci/setup test && .venv/bin/python -m pytest -q -p no:cacheprovider"
    assert test_cmd in readme and test_cmd in (ROOT / ".ci" / "run").read_text()
    assert "bash .ci/lock" in readme
