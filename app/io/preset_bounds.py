"""What the preset loader accepts beyond each class's own checks: the file's nesting depth,
array lengths, number magnitudes, dt's range and :data:`PRESET_BOUNDS` per key.
"""

from __future__ import annotations

import math
from typing import Any, Mapping

from app.io.preset_fields import PresetError, _shown

#: What the loader accepts beyond each class's own checks (the same rules for `preset
#: check`, `--preset`, the app's upload and the fuzz tests): the file's nesting depth, the
#: length of any array, the magnitude of any number, dt's range and, per key, the range of
#: every value (every element of a per-joint list). A value the panel cannot show or the
#: plant cannot run (K = 1e305, dt = 1e-9, q0 = 1e308) is refused with one line.
MAX_NESTING = 8
MAX_ARRAY = 16
MAX_MAGNITUDE = 1e9
DT_RANGE = (1e-4, 1e-2)
#: Keys where ±inf means something (the 1-DOF wall's surface: none).
INFINITE_OK = ("environment.surface",)
PRESET_BOUNDS: dict[tuple[str, str], tuple[float, float]] = {
    ("controller", "K"): (0.0, 2e6), ("controller", "B"): (0.0, 3e4),
    ("controller", "L"): (0.0, 2e6), ("controller", "M"): (0.0, 200.0),
    ("controller", "H"): (0.0, 10.0), ("controller", "J"): (0.0, 2.0),
    ("controller", "F"): (0.0, 1e3),
    ("virtual_object", "m"): (0.0, 1e4), ("virtual_object", "b"): (0.0, 1e5),
    ("virtual_object", "m_t"): (0.0, 1e4), ("virtual_object", "b_t"): (0.0, 1e5),
    ("virtual_object", "m_r"): (0.0, 1e3), ("virtual_object", "b_r"): (0.0, 1e4),
    ("virtual_object", "v_max"): (0.0, 100.0),
    ("hand", "stiffness"): (0.0, 1e5), ("hand", "damping"): (0.0, 1e4),
    ("hand", "max_force"): (0.0, 1e4),
    ("environment", "stiffness"): (0.0, 1e8),
    ("scenario", "duration"): (0.0, 3600.0),
    ("scenario", "f_d"): (-1e4, 1e4), ("scenario", "f_d_switch"): (-1e4, 1e4),
    ("scenario", "f_d_period"): (1e-3, 1e4),
    ("scenario", "hand_amplitude"): (0.0, 2.0), ("scenario", "hand_frequency"): (0.0, 20.0),
}


def _check_nesting(text: str) -> None:
    """Refuse TOML nested deeper than MAX_NESTING brackets/braces, before parsing (tomllib
    recurses once per level). Strings and comments are skipped."""
    depth, i, n = 0, 0, len(text)
    while i < n:
        c = text[i]
        if c == "#":
            j = text.find("\n", i)
            i = n if j < 0 else j
        elif c in "\"'":
            quote = c * 3 if text.startswith(c * 3, i) else c
            i += len(quote)
            while i < n and not text.startswith(quote, i):
                if len(quote) == 1 and text[i] == "\n":
                    break
                i += 2 if c == '"' and text[i] == "\\" else 1
            i += len(quote)
            continue
        elif c in "[{":
            depth += 1
            if depth > MAX_NESTING:
                raise PresetError(f"nested deeper than {MAX_NESTING} levels")
        elif c in "]}":
            depth = max(0, depth - 1)
        i += 1


def _check_limits(data: Mapping[str, Any]) -> None:
    """Array lengths and number magnitudes (anywhere in the file), and dt."""
    stack: list[tuple[str, Any]] = [("", data)]
    while stack:  # iterative: the depth is bounded already, the size is not
        where, value = stack.pop()
        if isinstance(value, Mapping):
            stack.extend((f"{where}.{_shown(str(k))}" if where else _shown(str(k)), v)
                         for k, v in value.items())
        elif isinstance(value, list):
            if len(value) > MAX_ARRAY:
                raise PresetError(f"{where} has {len(value)} values; at most {MAX_ARRAY}")
            stack.extend((f"{where}[{i}]", v) for i, v in enumerate(value))
        elif isinstance(value, (int, float)) and not isinstance(value, bool):
            if not (abs(value) <= MAX_MAGNITUDE or (where in INFINITE_OK and math.isinf(value))):
                raise PresetError(f"{where} = {value!r} is out of range; |value| <= "
                                  f"{MAX_MAGNITUDE:g} and finite")
    dt = data.get("dt", 1e-3)
    if isinstance(dt, (int, float)) and not isinstance(dt, bool):
        if not DT_RANGE[0] <= dt <= DT_RANGE[1]:
            raise PresetError(f"dt = {dt!r} is out of range; allowed range "
                              f"[{DT_RANGE[0]:g}, {DT_RANGE[1]:g}] s")


def _check_ranges(data: Mapping[str, Any]) -> None:
    """PRESET_BOUNDS, after each class's own checks (whose messages come first)."""
    for (section, key), (lo, hi) in PRESET_BOUNDS.items():
        table = data.get(section)
        value = table.get(key) if isinstance(table, Mapping) else None
        for v in value if isinstance(value, list) else [value]:
            if isinstance(v, (int, float)) and not isinstance(v, bool) and not lo <= v <= hi:
                raise PresetError(f"{section}.{key} = {v!r} is out of range; allowed "
                                  f"[{lo:g}, {hi:g}]")
