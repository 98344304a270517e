"""A preset's ``[uncertainty]`` table: ranges over the plant and its environment (robust,
tune), the names that apply to a plant, and their check.
"""

from __future__ import annotations

import difflib
import math
from typing import Any, Mapping

from app.io.preset_fields import PresetError, Scenario, _shown

#: name -> (what, unit, lowest allowed value, lowest is excluded) on the 1-DOF robot:
#: absolute SI values.
UNCERTAINTY_1DOF = {
    "mass": ("robot mass M_r", "kg", 0.0, True),
    "coulomb": ("Coulomb friction F_c", "N", 0.0, False),
    "viscous": ("viscous friction", "N·s/m", 0.0, False),
    "stiffness": ("the wall's stiffness", "N/m", 0.0, True),
    "rubber_factor": ("factor on the rubber's φ (c1 and c3 of Fig. 4(b))", "×", 0.0, True),
    "noise_std": ("force sensor noise (standard deviation)", "N", 0.0, False),
    "delay": ("force sensor delay", "samples", 0.0, False),
    "hand_period": ("scale on the scripted hand's period", "×", 0.0, True),
    "hand_amplitude": ("scale on the scripted hand's amplitude", "×", 0.0, False),
}
#: On an arm: scales on the preset's per-joint values, but payload (absolute, at the tool).
UNCERTAINTY_ARM = {
    "coulomb": ("scale on the per-joint Coulomb friction", "×", 0.0, False),
    "viscous": ("scale on the per-joint viscous friction", "×", 0.0, False),
    "rotor_inertia": ("scale on the per-joint rotor inertia (armature)", "×", 0.0, False),
    "payload": ("payload mass at the tool", "kg", 0.0, False),
    # the scripted hand's scales are the same on any plant
    **{name: UNCERTAINTY_1DOF[name] for name in ("hand_period", "hand_amplitude")},
}
UNCERTAINTY_NAMES = tuple(dict.fromkeys([*UNCERTAINTY_1DOF, *UNCERTAINTY_ARM]))


def uncertainty_names(plant: Mapping[str, Any], environment: Mapping[str, Any],
                      scenario: Scenario) -> dict:
    """The ``[uncertainty]`` names that apply to this plant, environment and scenario."""
    table = dict(UNCERTAINTY_ARM if plant.get("kind") == "arm" else UNCERTAINTY_1DOF)
    env = environment.get("kind")
    if env != "wall":
        table.pop("stiffness", None)
    if env != "rubber":
        table.pop("rubber_factor", None)
    if scenario.hand_motion == "none":
        table.pop("hand_period", None)
        table.pop("hand_amplitude", None)
    return table


def check_uncertainty(data: Any, plant: Mapping[str, Any], environment: Mapping[str, Any],
                      scenario: Scenario, where: str = "") -> dict:
    """Validate ``name = [lo, hi]`` entries; returns ``{name: (lo, hi)}`` (floats).

    Raises :class:`PresetError` (one line) for a name that is unknown or does not apply
    to the plant, a range that is not two finite numbers with LO <= HI, or a value below
    the name's bound (a delay must be whole samples).
    """
    if not isinstance(data, Mapping):
        raise PresetError("[uncertainty] must be a table of name = [lo, hi]")
    valid = uncertainty_names(plant, environment, scenario)
    out = {}
    for name, rng in data.items():
        if name not in valid:
            if name in UNCERTAINTY_NAMES:
                what = ("an arm" if plant.get("kind") == "arm" else "the 1-DOF robot")
                raise PresetError(
                    f"{where}{_shown(name)} does not apply to this preset ({what}, environment "
                    f"{environment.get('kind')!r}, hand motion {scenario.hand_motion!r}); "
                    f"applicable: {', '.join(valid)}")
            near = difflib.get_close_matches(str(name), list(valid), n=1)
            hint = f" (did you mean {near[0]!r}?)" if near else ""
            raise PresetError(f"unknown uncertainty name {where}{_shown(name)}{hint}; "
                              f"valid: {', '.join(valid)}")
        if (not isinstance(rng, (list, tuple)) or len(rng) != 2
                or any(isinstance(x, bool) or not isinstance(x, (int, float)) for x in rng)):
            raise PresetError(f"{where}{name} must be [lo, hi] (two numbers), got {rng!r}")
        lo, hi = float(rng[0]), float(rng[1])
        if not (math.isfinite(lo) and math.isfinite(hi)):
            raise PresetError(f"{where}{name} = [{lo!r}, {hi!r}] must be finite")
        if lo > hi:
            raise PresetError(f"{where}{name} = [{lo:g}, {hi:g}]: LO > HI")
        _, unit, low, strict = valid[name]
        if lo < low or (strict and lo <= low):
            rng_text = f"({low:g}, inf)" if strict else f"[{low:g}, inf)"
            raise PresetError(f"{where}{name} = [{lo:g}, {hi:g}] is out of range; allowed "
                              f"{rng_text} {unit}")
        if name == "delay" and (lo != int(lo) or hi != int(hi)):
            raise PresetError(f"{where}delay = [{lo:g}, {hi:g}] must be whole samples")
        out[str(name)] = (lo, hi)
    return out
