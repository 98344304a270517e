"""Every file the repository names exists in it: a clone can follow each reference.

Checked in every tracked text file (code, README, docs, presets, tests):

- markdown links and images ``[text](target)`` to local files (and ``#anchors`` to headings);
- path-like mentions of markdown files (``docs/design.md``, ``errata.md``) in docstrings,
  comments and prose, resolved from the repository's root or from the mentioning file's folder;
- in the README and ``docs/``, back-quoted paths under the top-level folders (``app/run/loop.py``);
- nothing points outside the repository (``../shared``).
"""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
TEXT_SUFFIXES = {".py", ".md", ".toml", ".txt", ".cfg", ".yaml", ".yml", ".json", ".c", ".h"}
TOP_FOLDERS = ("app", "controllers", "plants", "presets", "tests", "docs", "psmc_tuner")

LINK = re.compile(r"\]\(([^)\s]+)\)")
MD_MENTION = re.compile(r"(?<![\w/.-])((?:\.\./)*[\w.-]+(?:/[\w.-]+)*\.md)\b")
BACKQUOTED_PATH = re.compile(r"`((?:%s)/[\w./-]*)`" % "|".join(TOP_FOLDERS))
OUTSIDE = re.compile(r"\.\./shared|/work/shared")


def _text_files() -> list[Path]:
    """The repository's text files: tracked ones and new ones not yet committed."""
    out = subprocess.run(
        ["git", "ls-files", "--cached", "--others", "--exclude-standard"],
        cwd=ROOT, capture_output=True, text=True, check=True,
    ).stdout.split()
    return sorted(ROOT / p for p in out if Path(p).suffix in TEXT_SUFFIXES and (ROOT / p).is_file())


def _slug(heading: str) -> str:
    """GitHub's anchor of a markdown heading."""
    s = heading.strip().lower()
    s = re.sub(r"[^\w\- ]", "", s)
    return s.replace(" ", "-")


def _anchors(md: Path) -> set[str]:
    return {_slug(m.group(1)) for m in re.finditer(r"^#+\s+(.*)$", md.read_text(), re.M)}


def dangling(path: Path, text: str) -> list[str]:
    """References in ``text`` (the content of ``path``) that lead nowhere."""
    bad = []
    here = path.parent
    bad += [f"points outside the repository: {m.group(0)!r}" for m in OUTSIDE.finditer(text)]
    if path.suffix == ".md":
        for m in LINK.finditer(text):
            target = m.group(1)
            if re.match(r"[a-z]+:", target) or "{" in target:
                continue  # a URL, or a format string in code shown in the page
            file, _, anchor = target.partition("#")
            dest = (here / file) if file else path
            if not dest.exists():
                bad.append(f"link to a missing file: {target}")
            elif anchor and dest.suffix == ".md" and anchor not in _anchors(dest):
                bad.append(f"link to a missing heading: {target}")
        if path.parent == ROOT or ROOT / "docs" in path.parents:
            for m in BACKQUOTED_PATH.finditer(text):
                name = m.group(1).rstrip(".")
                if not (ROOT / name).exists():
                    bad.append(f"names a missing path: {name}")
    for m in MD_MENTION.finditer(text):
        name = m.group(1)
        if not ((ROOT / name).exists() or (here / name).exists()):
            bad.append(f"names a missing file: {name}")
    return bad


@pytest.mark.parametrize("path", _text_files(), ids=lambda p: str(p.relative_to(ROOT)))
def test_every_reference_resolves(path):
    if path == Path(__file__).resolve():
        return  # this file names missing files on purpose, in the test below
    bad = dangling(path, path.read_text(errors="replace"))
    assert not bad, f"{path.relative_to(ROOT)}: " + "; ".join(bad)


def test_the_check_catches_dangling_references():
    """Each kind of dangling reference is seen; valid ones are not."""
    readme = ROOT / "README.md"
    assert dangling(readme, "see [the design](docs/design.md) and [x](#development)") == []
    assert dangling(readme, "see [it](docs/nowhere.md)")
    assert dangling(readme, "see [it](#no-such-heading)") == ["link to a missing heading: "
                                                               "#no-such-heading"]
    assert dangling(readme, "the loop is in `app/run/no_such_module.py`")
    assert dangling(ROOT / "app" / "cli.py", '"""The order (DESIGN.md)."""')
    assert dangling(ROOT / "app" / "cli.py", "# see ../shared/paper/notes")
    assert dangling(ROOT / "app" / "cli.py", "# see docs/errata.md") == []
    assert dangling(ROOT / "docs" / "design.md", "as in errata.md") == []
