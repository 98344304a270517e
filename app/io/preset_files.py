"""Presets on disk: the shipped ones in ``presets/`` by name, and a file by path (TOML, or an
export in JSON or YAML, :mod:`app.io.export`).
"""

from __future__ import annotations

from pathlib import Path

from app.io.preset_fields import PresetError
from app.io.preset_schema import Preset, parse_preset
from presets import PRESET_DIR


def load_shipped_preset(name: str) -> Preset:
    """A shipped preset by name only (what the app's *load preset* takes from a client):
    any other string (a path, a symlink's name, ``/dev/zero``) is refused before the file
    system is touched beyond listing ``presets/``."""
    if not isinstance(name, str) or name not in list_presets():
        raise PresetError(f"no shipped preset named {str(name)[:80]!r}")
    path = PRESET_DIR / f"{name}.toml"
    if path.is_symlink() or not path.is_file():
        raise PresetError(f"preset {name!r} is not a regular file in presets/")
    return parse_preset(path.read_bytes(), source=str(path))


def list_presets() -> list[str]:
    """Names of the shipped presets (files in ``presets/``)."""
    return sorted(p.stem for p in PRESET_DIR.glob("*.toml"))


def load_preset(name_or_path: str | Path) -> Preset:
    """Load a shipped preset by name, or a file by path: TOML, or an export in JSON or YAML
    (:mod:`app.io.export`, by the suffix ``.json``, ``.yaml``, ``.yml``)."""
    path = Path(name_or_path)
    if not path.suffix and not path.exists():
        path = PRESET_DIR / f"{name_or_path}.toml"
        if not path.exists():
            raise PresetError(
                f"no preset named {str(name_or_path)!r}; "
                f"shipped presets: {', '.join(list_presets())}"
            )
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise PresetError(f"cannot read {path}: {exc.strerror or exc}") from None
    if path.suffix.lower() in (".json", ".yaml", ".yml"):  # exports (app.io.export)
        from app.io.export import READERS

        return READERS[path.suffix.lower()](data, source=str(path))
    return parse_preset(data, source=str(path))
