"""Map axes: ``NAME:LOW:HIGH:COUNT``, and what a value on an axis changes in a preset.

On the 1-DOF robot (``[plant] kind = "joint1dof"``) an axis value is the parameter itself:

======== ====================================================== =================
name     what                                                   unit
======== ====================================================== =================
K B L    servo gains of (36) / (7)                              N/m, N·s/m, N/(m·s)
M H J F  AFF mass, sliding-surface H and J, force bound          kg, s, s², N
m b      the virtual object (6)                                 kg, N·s/m
mass     the robot's mass M_r along the arc                     kg
friction the robot's Coulomb friction F_c                       N
stiffness the environment: a wall's k [N/m]; for the rubber      N/m or ×
         sheet a factor on φ (c1 and c3 of Fig. 4(b), 1 = the fit)
======== ====================================================== =================

On an arm (exp4) a value is a **scale** on the preset's value (1 = the preset), so that
per-joint gains (Table I) keep their ratios: ``K:0.5:2:8`` runs K × 0.5 ... K × 2 on
every joint. The arm's axes are the gains and m, b.

The robot starts where the preset's scenario puts it, recomputed for each cell (a stiffer
wall moves the start of Exp. I's "light initial contact").
"""

from __future__ import annotations

import dataclasses
import math
import warnings

import numpy as np

from app.io.presets import Preset, PresetError, build_plant
from app.io.spec_text import parse_bounds, split_spec
from controllers import GainError, GainWarning
from controllers.errors import PsmcError
from plants.contact import RubberSheet

GAIN_AXES = ("K", "B", "L", "M", "H", "J", "F")
#: Axis name -> (what, unit on the 1-DOF robot).
AXES_1DOF = {
    "K": ("P gain", "N/m"),
    "B": ("D gain", "N·s/m"),
    "L": ("I gain", "N/(m·s)"),
    "M": ("AFF mass", "kg"),
    "H": ("sliding surface H", "s"),
    "J": ("sliding surface J", "s²"),
    "F": ("force bound", "N"),
    "m": ("virtual object mass", "kg"),
    "b": ("virtual object damping", "N·s/m"),
    "mass": ("robot mass M_r", "kg"),
    "friction": ("Coulomb friction F_c", "N"),
    "stiffness": ("environment stiffness", "N/m"),
}
AXES_ARM = GAIN_AXES + ("m", "b")
MAX_COUNT = 256


class AxisError(PsmcError, ValueError):
    """A bad ``--x`` / ``--y``: the message is one line for the user."""


@dataclasses.dataclass(frozen=True)
class Axis:
    """One map axis: ``count`` values from ``low`` to ``high``, linear or log spaced."""

    name: str
    low: float
    high: float
    count: int
    log: bool = False

    @property
    def values(self) -> list[float]:
        """The cell values, ``low`` and ``high`` included."""
        if self.count == 1:
            return [float(self.low)]
        if self.log:
            return [float(v) for v in np.geomspace(self.low, self.high, self.count)]
        return [float(v) for v in np.linspace(self.low, self.high, self.count)]

    def to_json(self, unit: str = "") -> dict:
        return {"name": self.name, "values": self.values, "log": self.log, "unit": unit}


def is_arm(preset: Preset) -> bool:
    return preset.plant.get("kind") == "arm"


def valid_names(preset: Preset | None = None) -> tuple[str, ...]:
    """The axis names allowed for ``preset`` (1-DOF names when None)."""
    return AXES_ARM if preset is not None and is_arm(preset) else tuple(AXES_1DOF)


def parse_axis(text: str, log: bool = False, preset: Preset | None = None) -> Axis:
    """``NAME:LOW:HIGH:COUNT`` -> :class:`Axis`; :class:`AxisError` names what is wrong."""
    names = valid_names(preset)
    name, low_s, high_s, count_s = split_spec(
        text, 4, f"axis {text!r} must be NAME:LOW:HIGH:COUNT, e.g. K:1e4:3e5:32; valid names: "
        f"{', '.join(names)}", AxisError)
    if name not in names:
        where = " on an arm preset" if preset is not None and is_arm(preset) else ""
        raise AxisError(f"unknown axis {name!r}{where}; valid names: {', '.join(names)}")
    low, high = parse_bounds(f"axis {name}", low_s, high_s, AxisError)
    try:
        count = int(count_s)
    except ValueError:
        raise AxisError(f"axis {name}: COUNT must be an integer, got {count_s!r}") from None
    if not (math.isfinite(low) and math.isfinite(high)) or not low < high:
        raise AxisError(f"axis {name}: need finite LOW < HIGH, got {low_s}:{high_s}")
    if not 2 <= count <= MAX_COUNT:
        raise AxisError(f"axis {name}: COUNT = {count} is out of range; allowed 2..{MAX_COUNT}")
    if log and low <= 0.0:
        raise AxisError(f"axis {name}: --log needs LOW > 0, got {low_s}")
    axis = Axis(name, low, high, count, bool(log))
    if preset is not None:
        for value in (low, high):  # the library's own range checks, once, with its message
            try:
                apply(preset, {name: value})
            except (ValueError, PresetError) as exc:
                raise AxisError(f"axis {name}: {exc}") from None
    return axis


def unit(preset: Preset, name: str) -> str:
    """The unit of axis ``name``'s values on ``preset``."""
    if is_arm(preset):
        return "× preset"
    if name == "stiffness" and preset.environment.get("kind") == "rubber":
        return "× Fig. 4(b)"
    return AXES_1DOF[name][1]


def preset_value(preset: Preset, name: str) -> float | None:
    """Where the preset itself sits on axis ``name`` (1 on an arm: the scale)."""
    if is_arm(preset):
        return 1.0
    if name in GAIN_AXES:
        return float(np.ravel(getattr(preset.gains, name))[0])
    if name in ("m", "b"):
        return float(np.ravel(getattr(preset.virtual_object, name))[0])
    if name == "mass":
        return float(preset.plant.get("mass", 10.0))
    if name == "friction":
        return float(preset.plant.get("coulomb", 10.0))
    kind = preset.environment.get("kind")
    if kind == "wall":
        return float(preset.environment.get("stiffness", 2e5))
    if kind == "rubber":
        return 1.0
    return None


def apply(preset: Preset, values: dict[str, float]) -> Preset:
    """``preset`` with the axis values set (validated by the classes that hold them).

    Raises ``ValueError`` (a :class:`GainError`, :class:`PresetError` or :class:`AxisError`)
    with a one-line message when a value is out of its range.
    """
    arm = is_arm(preset)
    gains = preset.gains
    gain_changes = {}
    vo = {"m": preset.virtual_object.m, "b": preset.virtual_object.b}
    plant = dict(preset.plant)
    env = dict(preset.environment)
    for name, value in values.items():
        value = float(value)
        if name in GAIN_AXES:
            base = getattr(gains, name)
            gain_changes[name] = base * value if arm else value
        elif name in ("m", "b"):
            vo[name] = vo[name] * value if arm else value
        elif arm:
            raise AxisError(f"unknown axis {name!r} on an arm preset; "
                            f"valid names: {', '.join(AXES_ARM)}")
        elif name == "mass":
            plant["mass"] = value
        elif name == "friction":
            plant["coulomb"] = value
        elif name == "stiffness":
            _set_stiffness(env, value)
        else:
            raise AxisError(f"unknown axis {name!r}; valid names: {', '.join(AXES_1DOF)}")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", GainWarning)  # J > H²/4 is a region of the map
        try:
            if gain_changes:
                gains = gains.replace(**gain_changes)
            virtual_object = (dataclasses.replace(preset.virtual_object, **vo)  # limits kept
                              if {"m", "b"} & set(values) else preset.virtual_object)
        except GainError as exc:
            raise AxisError(str(exc)) from None
    cell = dataclasses.replace(preset, gains=gains, virtual_object=virtual_object, plant=plant,
                               environment=env)
    if not arm and (plant != preset.plant or env != preset.environment):
        try:
            build_plant(cell)  # Joint1DOFParams / Wall / RubberSheet validate their fields
        except (ValueError, TypeError) as exc:
            raise AxisError(str(exc)) from None
    return cell


def _set_stiffness(env: dict, value: float) -> None:
    kind = env.get("kind")
    if kind == "wall":
        env["stiffness"] = value
    elif kind == "rubber":
        base = RubberSheet(**{k: v for k, v in env.items() if k in ("c1", "c3")})
        env["c1"], env["c3"] = base.c1 * value, base.c3 * value
    else:
        raise AxisError(f"axis stiffness: the preset's environment is {kind!r}, which has no "
                        "stiffness (use a wall or rubber preset)")
