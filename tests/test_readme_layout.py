"""The README's layout table and ``docs/design.md`` match the tree.

A newcomer reads the table in *What is inside* to find a module. Two ways it can mislead:
a package with no row (a room nobody mentions), and a row that names a module that is no
longer there (moved or renamed, the table not updated). Both fail here:

- every first-party package (a folder with ``__init__.py``) has a row of its own, or is
  named in the row of its parent;
- every back-quoted file name in a row (``loop.py``, ``kernel_buffers.py``) exists in that
  row's folder (or, written as a path, from the repository's root);
- ``docs/design.md`` names every top-level package, and every ``app/`` sub-package.
"""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("app", "controllers", "plants", "psmc_tuner")
ROW = re.compile(r"^\| `([\w./-]+)` \| (.*) \|$", re.M)
NAME = re.compile(r"`([\w./-]+\.(?:py|h|c))`")


def layout_rows(readme: str) -> dict[str, str]:
    """``folder or file -> the row's text``, from the table under *What is inside*."""
    section = readme.split("## What is inside", 1)[1].split("\n## ", 1)[0]
    return {m.group(1): m.group(2) for m in ROW.finditer(section)}


def packages() -> list[str]:
    """Every first-party package folder, as ``app/run/``."""
    return sorted(
        str(p.parent.relative_to(ROOT)) + "/"
        for pkg in PACKAGES for p in (ROOT / pkg).rglob("__init__.py")
    )


def problems(rows: dict[str, str], root: Path = ROOT) -> list[str]:
    bad = []
    for pkg in packages() if root == ROOT else []:
        parent = pkg.rsplit("/", 2)[0] + "/"
        if pkg not in rows and pkg.rstrip("/") not in rows.get(parent, ""):
            bad.append(f"package {pkg} has no row in the README's layout table")
    for key, text in rows.items():
        folder = root / key if key.endswith("/") else root
        for name in NAME.findall(text):
            if not ((folder / name).exists() or (root / name).exists()):
                bad.append(f"the row of {key} names {name}, which is not there")
    return bad


def test_the_layout_table_matches_the_tree():
    rows = layout_rows((ROOT / "README.md").read_text())
    assert len(rows) >= 10, "the README's layout table was not found"
    assert problems(rows) == []


def test_the_check_catches_a_missing_module_and_a_missing_row(tmp_path):
    (tmp_path / "app" / "run").mkdir(parents=True)
    (tmp_path / "app" / "run" / "loop.py").write_text("")
    rows = {"app/run/": "the runner (`loop.py`) and the fused loop (`fast1dof.py`)"}
    assert problems(rows, tmp_path) == ["the row of app/run/ names fast1dof.py, which is not there"]
    rows = {k: v for k, v in layout_rows((ROOT / "README.md").read_text()).items()
            if k != "app/run/"}
    assert "package app/run/ has no row in the README's layout table" in problems(rows)


def test_the_design_names_every_package():
    design = (ROOT / "docs/design.md").read_text()
    wanted = [p for p in packages() if p.count("/") == 1 or p.startswith("app/")]
    missing = [p for p in wanted if f"`{p}`" not in design and f"`{p.rstrip('/')}`" not in design]
    assert missing == [], f"docs/design.md does not name {missing}"
