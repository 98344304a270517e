"""The values inside a preset's tables: the error, ``[scenario]``, ``[virtual_object]``, the
registries of ``plants/`` classes that ``[plant]``, ``[environment]``, ``[hand]`` and
``[sensor]`` name, and the checks that coerce a table's values to those classes' fields.

The bottom of the preset modules (:mod:`app.io.presets` lists them): it imports none of
them.
"""

from __future__ import annotations

import dataclasses
import difflib
import importlib
import inspect
import math
from typing import Any, Callable, Mapping

import numpy as np

from controllers import CartesianAdmittance, GainError
from controllers.errors import PsmcError
from controllers.gains import check_value

MAX_PRESET_BYTES = 1 << 20


class PresetError(PsmcError, ValueError):
    """A preset file or value is invalid; the message is shown to the user as it is."""


# --------------------------------------------------------------------------------------
# Scenario: what happens over time (f_d schedule, scripted hand, start state)
# --------------------------------------------------------------------------------------
SCENARIO_KINDS = ("free", "exp1", "exp2", "exp3", "exp4")
HAND_MOTIONS = ("none", "back_and_forth", "circle")


@dataclasses.dataclass(frozen=True)
class Scenario:
    """Time-varying inputs of a run.

    Attributes:
        kind: label of the scenario ("free" = nothing scripted, or the experiment it mimics).
        duration: length of a headless run [s].
        f_d: constant desired force [N] (used when ``f_d_switch`` is empty).
        f_d_switch: desired forces cycled through every ``f_d_period`` seconds [N]
            (Exp. I: ``[-8.0, -3.0]``).
        f_d_period: switching period of ``f_d_switch`` [s].
        start_gap: initial distance from the environment surface [m] (Exp. II: 0.01).
        start_force: with ``start_gap = 0``, the robot starts at rest pressing the
            environment with this force [N] (Exp. I's "light initial contact").
        hand_motion: scripted hand target: "none", "back_and_forth" (Exp. III) or "circle"
            (Exp. IV).
        hand_amplitude: back-and-forth amplitude [m] / circle radius [m].
        hand_frequency: motion frequency [Hz].
        hand_fade_in: the motion's amplitude ramps up over this time [s].
        hand_axis: direction of the back-and-forth motion of an arm's hand (3-D).
        hand_normal: normal of the circle's plane (3-D).
    """

    kind: str = "free"
    duration: float = 5.0
    f_d: float = 0.0
    f_d_switch: tuple = ()
    f_d_period: float = 0.5
    start_gap: float = 0.0
    start_force: float = 0.0
    hand_motion: str = "none"
    hand_amplitude: float = 0.1
    hand_frequency: float = 1.0
    hand_fade_in: float = 2.0
    hand_axis: tuple = (1.0, 0.0, 0.0)
    hand_normal: tuple = (0.0, 0.0, 1.0)

    def __post_init__(self) -> None:
        if self.kind not in SCENARIO_KINDS:
            raise ValueError(f"kind = {self.kind!r} is not one of {', '.join(SCENARIO_KINDS)}")
        if self.hand_motion not in HAND_MOTIONS:
            raise ValueError(
                f"hand_motion = {self.hand_motion!r} is not one of {', '.join(HAND_MOTIONS)}"
            )
        for name, low, strict in (
            ("duration", 0.0, True),
            ("f_d_period", 0.0, True),
            ("start_gap", 0.0, False),
            ("start_force", 0.0, False),
            ("hand_amplitude", 0.0, False),
            ("hand_frequency", 0.0, False),
            ("hand_fade_in", 0.0, False),
        ):
            v = getattr(self, name)
            if not math.isfinite(v) or (v <= low if strict else v < low):
                rng = f"({low:g}, inf)" if strict else f"[{low:g}, inf)"
                raise ValueError(f"{name} = {v!r} is out of range; allowed range {rng}")
        if not math.isfinite(self.f_d) or any(not math.isfinite(x) for x in self.f_d_switch):
            raise ValueError("f_d and f_d_switch must be finite numbers")
        object.__setattr__(self, "f_d_switch", tuple(float(x) for x in self.f_d_switch))
        for name in ("hand_axis", "hand_normal"):
            v = np.asarray(getattr(self, name), dtype=float)
            if v.shape != (3,) or not np.all(np.isfinite(v)) or not np.any(v):
                raise ValueError(f"{name} must be 3 finite numbers, not all zero")
            object.__setattr__(self, name, tuple(float(x) for x in v))

    def f_d_schedule(self) -> Callable[[float], float]:
        """The desired force as a function of time [N]."""
        if not self.f_d_switch:
            value = self.f_d
            return lambda t: value
        values, period = self.f_d_switch, self.f_d_period
        n = len(values)
        return lambda t: values[int(t // period) % n]


#: ``[virtual_object] limits``: the arm's URDF limits on the virtual object, or none.
VO_LIMITS = ("urdf", "none")
VO_SPACES = ("joint", "task")


@dataclasses.dataclass(frozen=True)
class VirtualObject:
    """Admittance virtual object (6): mass ``m`` [kg] (> 0) and damping ``b`` [N·s/m] (≥ 0).

    ``limits``: ``"urdf"`` (default) keeps an arm's virtual object inside the robot's URDF
    position and velocity limits (:mod:`controllers.admittance`, a departure from (40));
    ``"none"`` is the paper's unlimited (40). The 1-DOF robot has no limits either way.

    ``space``: ``"joint"`` (default, Sec. V-E: one object per joint, ``m`` and ``b``) or
    ``"task"`` (an arm only, all joints moving: one object for the tool pose,
    :class:`controllers.CartesianAdmittance` with ``m_t``, ``b_t``, ``m_r``, ``b_r``, each
    one number or a 3-diagonal, driven through the IK of :mod:`app.run.task_space`;
    ``grasp_offset`` is where the hand acts, from the tool point, in the object's axes [m]).
    Both sets are kept, so switching the space back and forth loses neither.
    ``v_max``: with ``"urdf"``, a speed limit [rad/s] (scalar or per joint) used instead of
    the URDF's velocity limits (None: the URDF's).
    """

    m: Any = 1.0
    b: Any = 1.0
    limits: str = "urdf"
    space: str = "joint"
    m_t: Any = 40.0
    b_t: Any = 200.0
    m_r: Any = 0.4
    b_r: Any = 2.0
    grasp_offset: tuple = (0.0, 0.0, 0.0)
    v_max: Any = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "m", check_value("m", self.m, strict=True))
        object.__setattr__(self, "b", check_value("b", self.b))
        if self.limits not in VO_LIMITS:
            raise GainError(f"limits = {self.limits!r}; allowed: {', '.join(VO_LIMITS)}")
        if self.space not in VO_SPACES:
            raise GainError(f"space = {self.space!r}; allowed: {', '.join(VO_SPACES)}")
        CartesianAdmittance(self.m_t, self.b_t, self.m_r, self.b_r)  # validates the four
        for name in ("m_t", "b_t", "m_r", "b_r"):
            object.__setattr__(self, name, check_value(name, getattr(self, name)))
        try:
            r = tuple(float(x) for x in np.asarray(self.grasp_offset, dtype=float).reshape(3))
        except (TypeError, ValueError):
            raise GainError(f"grasp_offset must be 3 numbers [m], got {self.grasp_offset!r}"
                            ) from None
        if not all(math.isfinite(x) for x in r):
            raise GainError(f"grasp_offset must be finite, got {self.grasp_offset!r}")
        object.__setattr__(self, "grasp_offset", r)
        if self.v_max is not None:
            object.__setattr__(self, "v_max", check_value("v_max", self.v_max, strict=True))

    @property
    def task_object(self):
        """The task-space object's parameters (:class:`app.run.task_space.TaskObject`)."""
        from app.run.task_space import TaskObject

        return TaskObject(self.m_t, self.b_t, self.m_r, self.b_r, self.grasp_offset)


# --------------------------------------------------------------------------------------
# Registries: preset sections -> classes in plants/ (imported lazily)
# --------------------------------------------------------------------------------------
PLANT_KINDS = {
    "joint1dof": ("plants.joint1dof", "Joint1DOFParams"),
    "arm": ("plants.arm", "ArmParams"),
}
ENV_KINDS = {
    "joint1dof": {
        "none": ("plants.contact", "NoContact"),
        "wall": ("plants.contact", "Wall"),
        "rubber": ("plants.contact", "RubberSheet"),
    },
    "arm": {
        "none": ("plants.task_env", "NoContact"),
        "wall": ("plants.task_env", "PlaneWall"),
        "pole": ("plants.task_env", "Pole"),
    },
}
HAND_CLASS = ("plants.hand", "HandParams")
SENSOR_CLASS = ("plants.sensor", "SensorParams")


def _load_class(spec: tuple[str, str]) -> type:
    module, name = spec
    return getattr(importlib.import_module(module), name)


def _signature_fields(cls: type) -> dict[str, Any]:
    """Fields of the (dataclass) ``cls`` with their defaults (``Parameter.empty`` if none)."""
    out = {}
    for f in dataclasses.fields(cls):
        if not f.init:
            continue
        if f.default is not dataclasses.MISSING:
            out[f.name] = f.default
        elif f.default_factory is not dataclasses.MISSING:  # type: ignore[misc]
            out[f.name] = f.default_factory()  # type: ignore[misc]
        else:
            out[f.name] = inspect.Parameter.empty
    return out


def _shown(key: str) -> str:
    """A key as the message shows it: as typed if it is a plain name, else quoted."""
    return key if key.isprintable() and key.strip() == key and key else repr(key)


def _nearest(key: str, valid) -> str:
    match = difflib.get_close_matches(key, list(valid), n=1, cutoff=0.5)
    return (
        f" (did you mean {match[0]!r}?)" if match else f"; valid keys: {', '.join(sorted(valid))}"
    )


def _coerce(where: str, value: Any, default: Any) -> Any:
    """Check ``value`` against the type of ``default``; return it normalized."""

    def bad(expected: str) -> PresetError:
        return PresetError(f"{where} must be {expected}, got {value!r}")

    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise bad("true or false")
        return value
    if isinstance(default, int) and not isinstance(default, bool):
        if isinstance(value, bool) or not isinstance(value, int):
            raise bad("an integer")
        return value
    if isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, (int, float, list)):
            raise bad("a number")
        if isinstance(value, list):  # per-joint values where a scalar is the default
            if not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in value):
                raise bad("a number or a list of numbers")
            return [float(x) for x in value]
        return float(value)
    if isinstance(default, str):
        if not isinstance(value, str):
            raise bad("a string")
        return value
    if isinstance(default, (tuple, list, np.ndarray)) or default is None:
        if isinstance(value, bool):
            raise bad("a number or a list of numbers")
        if isinstance(value, (int, float)):
            return float(value)
        if isinstance(value, str) and default is None:
            return value
        if isinstance(value, list):
            if not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in value):
                raise bad("a list of numbers")
            return [float(x) for x in value]
        raise bad("a number or a list of numbers")
    return value


def _check_section(section: str, data: Mapping[str, Any], cls: type, skip=("kind",)) -> dict:
    """Validate ``data`` against the constructor of ``cls``; return the normalized dict."""
    if not isinstance(data, Mapping):
        raise PresetError(f"[{section}] must be a table, got {data!r}")
    fields = _signature_fields(cls)
    out: dict[str, Any] = {}
    for key, value in data.items():
        if key in skip:
            continue
        if key not in fields:
            raise PresetError(f"unknown key {section}.{_shown(key)}{_nearest(key, fields)}")
        out[key] = _coerce(f"{section}.{key}", value, fields[key])
    try:
        _instantiate(cls, out)
    except PresetError:
        raise
    except (ValueError, TypeError) as exc:
        raise PresetError(f"[{section}] {exc}") from None
    # Fill in the defaults, so an exported preset documents every value it runs with.
    full = {}
    for key, default in fields.items():
        value = out.get(key, default)
        if value is None or value is inspect.Parameter.empty:
            continue
        full[key] = list(value) if isinstance(value, tuple) else value
    return full


def _instantiate(cls: type, values: Mapping[str, Any]) -> Any:
    """``cls(**values)`` with TOML lists passed as tuples (the param classes are frozen)."""
    return cls(**{k: (tuple(v) if isinstance(v, list) else v) for k, v in values.items()})
