"""Names shared by the rerun modules: signals, entity paths, the ``--rerun`` modes, errors."""

from __future__ import annotations

import os
import re
import shutil
from pathlib import Path
from typing import NamedTuple, Sequence

from controllers.errors import PsmcError

#: Signal names as they appear in the entity paths (and in ``Trace`` / ``StepSample``).
SIGNALS = ("tau", "f", "f_d", "p", "p_d", "sigma", "saturated")

MODES = ("serve", "spawn", "save", "off")

#: History the gRPC server keeps for viewers that connect late (``--rerun-memory``); beyond it
#: rerun drops the oldest samples. A 6-joint lane at 1 kHz takes 1.6 MB/s (42 scalar entities,
#: ~36 B per sample), so this is about 3 min of one lane, 1 min of three, 17 min of a 1-DOF lane.
DEFAULT_SERVER_MEMORY = "256MiB"

_MEMORY_UNITS = {u.lower(): u for u in ("B", "kB", "MB", "GB", "TB", "KiB", "MiB", "GiB", "TiB")}


class RerunModeError(PsmcError, ValueError):
    """A ``--rerun`` value that is not one of the allowed modes."""


class RerunUnavailableError(PsmcError, RuntimeError):
    """The requested rerun sink cannot be opened here (no display, viewer binary missing, ...)."""


class RerunMemoryError(PsmcError, ValueError):
    """A ``--rerun-memory`` value that rerun would not take."""


class RerunMode(NamedTuple):
    """Parsed ``--rerun`` flag: ``mode`` in :data:`MODES`, ``path`` only for ``save``."""

    mode: str
    path: Path | None


def parse_rerun_mode(text: str) -> RerunMode:
    """Parse ``serve | spawn | save:FILE.rrd | off`` (``save FILE.rrd`` and ``save=FILE`` too).

    Raises:
        RerunModeError: naming the value and the allowed forms.
    """
    allowed = "allowed: serve, spawn, save:FILE.rrd, off"
    if not isinstance(text, str) or not text.strip():
        raise RerunModeError(f"--rerun: empty value ({allowed})")
    raw = text.strip()
    m = re.fullmatch(r"save\s*[:= ]\s*(.+)", raw, flags=re.IGNORECASE)
    if m:
        path = Path(m.group(1).strip()).expanduser()
        if path.suffix.lower() != ".rrd":
            raise RerunModeError(f"--rerun: save path {str(path)!r} must end in .rrd ({allowed})")
        if path.exists() and path.is_dir():
            raise RerunModeError(f"--rerun: save path {str(path)!r} is a directory ({allowed})")
        return RerunMode("save", path)
    mode = raw.lower()
    if mode == "save":
        raise RerunModeError(f"--rerun: save needs a file, e.g. save:run.rrd ({allowed})")
    if mode not in ("serve", "spawn", "off"):
        raise RerunModeError(f"--rerun: unknown mode {raw!r} ({allowed})")
    return RerunMode(mode, None)


def parse_memory_limit(text: str) -> str:
    """``--rerun-memory``: a size such as ``256MiB``, ``1.5GiB``, ``500MB`` or a share of the
    machine's RAM such as ``10%``; returned in the spelling rerun takes (``256mib`` ->
    ``256MiB``).

    Raises:
        RerunMemoryError: naming the value and the allowed forms.
    """
    allowed = "e.g. 256MiB, 1GiB, 500MB or 10% of RAM"
    raw = text.strip() if isinstance(text, str) else ""
    m = re.fullmatch(r"(\d+(?:\.\d*)?|\.\d+)\s*(%|[a-zA-Z]+)", raw)
    unit = m and (m.group(2) if m.group(2) == "%" else _MEMORY_UNITS.get(m.group(2).lower()))
    if not unit:
        raise RerunMemoryError(f"--rerun-memory: {text!r} is not a size ({allowed})")
    value = float(m.group(1))
    if value <= 0 or (unit == "%" and value > 100):
        raise RerunMemoryError(
            f"--rerun-memory: {text!r} must be more than 0{' and at most 100%' * (unit == '%')} "
            f"({allowed})"
        )
    number = m.group(1).rstrip(".")
    return f"{'0' if number.startswith('.') else ''}{number}{unit}"


# ---------------------------------------------------------------------------- entity paths


def lane_key(name: str) -> str:
    """Path-safe lane name: lower case, other chars -> ``_`` (``PSMC2+AFF`` -> ``psmc2_aff``)."""
    key = re.sub(r"[^a-z0-9_\-]+", "_", str(name).strip().lower()).strip("_")
    if not key:
        raise ValueError(
            f"lane name {name!r} has no letters or digits to build an entity path from"
        )
    return key


def lane_keys(names: Sequence[str]) -> list[str]:
    """:func:`lane_key` of each name; raises ``ValueError`` when two lanes map to the same path."""
    keys = [lane_key(n) for n in names]
    seen: dict[str, str] = {}
    for name, key in zip(names, keys):
        if key in seen:
            raise ValueError(
                f"lanes {seen[key]!r} and {name!r} both map to entity /{key}; rename one"
            )
        seen[key] = name
    return keys


def joint_keys(dof: int, joint_names: Sequence[str] | None = None) -> list[str]:
    """Entity names of the joints: sanitised ``joint_names`` or ``j1 .. j<dof>``."""
    if joint_names is None:
        return [f"j{j + 1}" for j in range(dof)]
    if len(joint_names) != dof:
        raise ValueError(f"joint_names: {len(joint_names)} names for {dof} joints")
    keys = [
        re.sub(r"[^A-Za-z0-9_\-]+", "_", str(n)).strip("_") or f"j{j + 1}"
        for j, n in enumerate(joint_names)
    ]
    if len(set(keys)) != len(keys):
        raise ValueError(f"joint_names: duplicates after sanitising: {keys}")
    return keys


def entity_path(lane: str, joint: str, signal: str) -> str:
    """``/<lane>/<joint>/<signal>`` (``lane`` and ``joint`` already path-safe)."""
    return f"/{lane}/{joint}/{signal}"


def rerun_binary() -> str | None:
    """The ``rerun`` binary shipped with rerun-sdk (``rerun_cli/rerun``), or one on PATH."""
    try:
        import rerun_cli

        exe = Path(rerun_cli.__file__).with_name("rerun")
        if exe.is_file() and os.access(exe, os.X_OK):
            return str(exe)
    except ImportError:
        pass
    return shutil.which("rerun")
