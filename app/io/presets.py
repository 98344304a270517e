"""TOML presets: load, validate, export, and build the closed loop they describe.

A preset is one TOML file with these tables (all optional except ``[controller]``)::

    name = "exp1-rubber"            # free text
    description = "..."
    dt = 0.001                      # sample time T [s], shared by servo, admittance, plant

    [controller]                    # variant and the gains of (36) / (7)
    variant = "psmc2+aff"           # one of controllers.VARIANTS
    compare = ["psmc2+aff", "psmc+aff", "spid+aff"]   # lanes for side-by-side runs
    retune = "paper"                # live gain change: "paper" (τ jumps) | "bumpless"
    K = 60000.0                     # scalar, or one value per joint: [30000.0, 100000.0, ...]
    B = 1000.0 ; L = 90000.0 ; M = 10.0 ; H = 0.4 ; J = 0.04 ; F = 20.0

    [virtual_object]                # admittance (6)/(40): m [kg], b [N·s/m] (per joint allowed)
    m = 1.0
    b = 1.0
    limits = "urdf"                 # arm: virtual object kept inside the URDF limits | "none"
    space = "joint"                 # arm: "joint" (one object per joint) | "task" (the tool pose)
    m_t = 40.0 ; b_t = 200.0        # task space: mass [kg], damping [N·s/m] (1 or 3 numbers)
    m_r = 0.4 ; b_r = 2.0           # task space: inertia [kg·m²], damping [N·m·s/rad]
    grasp_offset = [0.0, 0.0, 0.0]  # task space: where the hand acts, from the tool point [m]
    v_max = 1.0                     # arm: its speed limit [rad/s] instead of the URDF's (optional)

    [plant]                         # kind = "joint1dof" | "arm"; other keys: the plant's parameters
    [environment]                   # kind: none | wall | rubber (1-DOF), none | wall | pole (arm)
    [hand]                          # spring-damper hand: stiffness, damping, max_force
    [sensor]                        # force sensor: noise_std, cutoff_hz, order, seed, delay
    [scenario]                      # kind, duration, f_d schedule, scripted hand, start state
    [uncertainty]                   # name = [lo, hi]: the plant's ranges (robust, tune)

The keys of ``[plant]``, ``[environment]``, ``[hand]`` and ``[sensor]`` are exactly the
constructor parameters of the classes in ``plants/`` (``psmc-tuner preset schema`` prints
them), so the preset loader can never drift from the code. Every value is validated: an
unknown key is an error naming it and the nearest valid key; a wrong type or an
out-of-range value names the field and the allowed range.
"""

from __future__ import annotations

import dataclasses
import difflib
import importlib
import inspect
import math
import warnings
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np

from controllers import GAIN_FIELDS, RETUNE_MODES, VARIANTS, GainError, Gains
from controllers.errors import PsmcError
from presets import PRESET_DIR

try:  # Python 3.11+
    import tomllib
except ModuleNotFoundError:  # pragma: no cover - Python 3.10
    import tomli as tomllib  # type: ignore[no-redef]

import tomli_w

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
        from controllers import CartesianAdmittance
        from controllers.gains import check_value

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


# --------------------------------------------------------------------------------------
# The preset
# --------------------------------------------------------------------------------------
@dataclasses.dataclass(eq=False)
class Preset:
    """A validated preset. Build it with :func:`load_preset` or :func:`parse_preset`."""

    name: str = "untitled"
    description: str = ""
    dt: float = 1e-3
    variant: str = "psmc2+aff"
    compare: tuple[str, ...] = ("psmc2+aff", "psmc+aff", "spid+aff")
    retune: str = "paper"  # controllers.RETUNE_MODES: what a live gain change does
    gains: Gains = dataclasses.field(default_factory=Gains)
    virtual_object: VirtualObject = dataclasses.field(default_factory=VirtualObject)
    plant: dict = dataclasses.field(default_factory=lambda: {"kind": "joint1dof"})
    environment: dict = dataclasses.field(default_factory=lambda: {"kind": "none"})
    hand: dict = dataclasses.field(default_factory=dict)
    sensor: dict = dataclasses.field(default_factory=dict)
    scenario: Scenario = dataclasses.field(default_factory=Scenario)
    #: ``[uncertainty]``: name -> (lo, hi), the plant's ranges (:data:`UNCERTAINTY_NAMES`).
    uncertainty: dict = dataclasses.field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """The preset as plain TOML-able data (what :func:`preset_to_toml` writes)."""

        def plain(v):
            if isinstance(v, np.ndarray):
                return [float(x) for x in v.ravel()]
            if isinstance(v, tuple):
                return [plain(x) for x in v]
            return v

        controller = {"variant": self.variant, "compare": list(self.compare),
                      "retune": self.retune}
        controller.update({k: plain(v) for k, v in self.gains.as_dict().items()})
        scenario = {
            f.name: plain(getattr(self.scenario, f.name)) for f in dataclasses.fields(Scenario)
        }
        out: dict[str, Any] = {
            "name": self.name,
            "description": self.description,
            "dt": self.dt,
            "controller": controller,
            "virtual_object": {
                "m": plain(self.virtual_object.m),
                "b": plain(self.virtual_object.b),
                "limits": self.virtual_object.limits,
                "space": self.virtual_object.space,
                **{k: plain(getattr(self.virtual_object, k))
                   for k in ("m_t", "b_t", "m_r", "b_r", "grasp_offset")},
                **({} if self.virtual_object.v_max is None
                   else {"v_max": plain(self.virtual_object.v_max)}),
            },
            "plant": dict(self.plant),
            "environment": dict(self.environment),
            "hand": dict(self.hand),
            "sensor": dict(self.sensor),
            "scenario": scenario,
        }
        if self.uncertainty:
            out["uncertainty"] = {k: [float(lo), float(hi)]
                                  for k, (lo, hi) in self.uncertainty.items()}
        return out

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Preset) and self.to_dict() == other.to_dict()

    @property
    def dof(self) -> int:
        """Number of servo coordinates: 1 for the 1-DOF robot and the arm's base-joint mode."""
        if (
            self.plant.get("kind") == "arm"
            and self.plant.get("mode", "joint_space") != "base_joint"
        ):
            from plants.arm import load_robot  # the joint count only: no Arm, no kernels

            return int(load_robot(self.plant.get("robot", "ur5"))[0].nv)
        return 1

    def replace(self, **changes) -> "Preset":
        """A copy with some fields changed, validated again through the TOML path."""
        changed = dataclasses.replace(self, **changes)
        return parse_preset(preset_to_toml(changed), source=f"<{self.name}>")


def _drop_none(d: dict) -> dict:
    return {k: (_drop_none(v) if isinstance(v, dict) else v) for k, v in d.items() if v is not None}


TOP_KEYS = (
    "name",
    "description",
    "dt",
    "controller",
    "virtual_object",
    "plant",
    "environment",
    "hand",
    "sensor",
    "scenario",
    "uncertainty",
)


#: Tables of a preset file (``[controller]`` is required, the others take their defaults).
SECTIONS = ("controller", "virtual_object", "plant", "environment", "hand", "sensor", "scenario")


def preset_from_dict(data: Mapping[str, Any], source: str = "<preset>") -> Preset:
    """Validate plain data (as read from TOML) into a :class:`Preset`.

    Every problem is a one-line :class:`PresetError` naming ``source`` and the key; a value
    of a type that no check foresaw is refused the same way, never with another exception.
    """
    try:
        return _preset_from_dict(data)
    except PresetError as exc:
        raise PresetError(f"{source}: {exc}") from None
    except (TypeError, ValueError, AttributeError, KeyError, IndexError, OverflowError) as exc:
        detail = " ".join(str(exc).split()) or type(exc).__name__
        raise PresetError(f"{source}: invalid value ({detail})") from None


def _kind(section: str, table: Mapping[str, Any], default: str, allowed) -> str:
    kind = table.get("kind", default)
    if not isinstance(kind, str) or kind not in allowed:
        raise PresetError(f"{section}.kind = {kind!r} is not one of {', '.join(allowed)}")
    return kind


def _preset_from_dict(data: Mapping[str, Any]) -> Preset:
    if not isinstance(data, Mapping):
        raise PresetError("a preset must be a TOML table")
    for key in data:
        if key not in TOP_KEYS:
            raise PresetError(f"unknown key {key!r}{_nearest(key, TOP_KEYS)}")
    if "controller" not in data:
        raise PresetError("a preset needs a [controller] table (at least: variant = \"psmc2+aff\")")
    for section in SECTIONS:
        if section in data and not isinstance(data[section], Mapping):
            raise PresetError(f"[{section}] must be a table, got {type(data[section]).__name__}")
    _check_limits(data)
    name = data.get("name", "untitled")
    description = data.get("description", "")
    if not isinstance(name, str) or not isinstance(description, str):
        raise PresetError("name and description must be strings")
    dt = _coerce("dt", data.get("dt", 1e-3), 1e-3)
    if isinstance(dt, list) or not (math.isfinite(dt) and 0 < dt <= 0.1):
        raise PresetError(f"dt = {dt!r} is out of range; allowed range (0, 0.1] s")

    ctrl = dict(data["controller"])
    valid = ("variant", "compare", "retune") + tuple(GAIN_FIELDS)
    for key in ctrl:
        if key not in valid:
            raise PresetError(f"unknown key controller.{_shown(key)}{_nearest(key, valid)}")
    variant = ctrl.pop("variant", "psmc2+aff")
    compare = ctrl.pop("compare", ["psmc2+aff", "psmc+aff", "spid+aff"])
    retune = ctrl.pop("retune", "paper")
    if retune not in RETUNE_MODES:
        raise PresetError(f"controller.retune = {retune!r} is not one of "
                          f"{', '.join(RETUNE_MODES)}")
    for v in [variant, *(compare if isinstance(compare, list) else [compare])]:
        if not isinstance(v, str) or v not in VARIANTS:
            raise PresetError(f"controller variant {v!r} is not one of {', '.join(VARIANTS)}")
    if not isinstance(compare, list) or not 1 <= len(compare) <= 3:
        raise PresetError("controller.compare must be a list of 1 to 3 variants")
    gain_values = {}
    for key, value in ctrl.items():
        gain_values[key] = _coerce(f"controller.{key}", value, 1.0)
    try:
        import warnings

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            gains = Gains(
                **{k: (np.asarray(v) if isinstance(v, list) else v) for k, v in gain_values.items()}
            )
    except GainError as exc:
        raise PresetError(f"controller: {exc}") from None

    vo_data = data.get("virtual_object", {})
    if not isinstance(vo_data, Mapping):
        raise PresetError("[virtual_object] must be a table")
    vo_keys = ("m", "b", "limits", "space", "m_t", "b_t", "m_r", "b_r", "grasp_offset", "v_max")
    for key in vo_data:
        if key not in vo_keys:
            near = _nearest(key, vo_keys)
            raise PresetError(f"unknown key virtual_object.{_shown(key)}{near}")
    try:
        vo = VirtualObject(
            **{
                k: (
                    v
                    if k in ("limits", "space")
                    else _coerce(f"virtual_object.{k}", v, [0.0])
                    if k == "grasp_offset"
                    else np.asarray(_coerce(f"virtual_object.{k}", v, 1.0))
                    if isinstance(v, list)
                    else _coerce(f"virtual_object.{k}", v, 1.0)
                )
                for k, v in vo_data.items()
            }
        )
    except GainError as exc:
        raise PresetError(f"virtual_object: {exc}") from None

    plant_data = data.get("plant", {"kind": "joint1dof"})
    if not isinstance(plant_data, Mapping):
        raise PresetError("[plant] must be a table")
    kind = _kind("plant", plant_data, "joint1dof", PLANT_KINDS)
    plant = {"kind": kind, **_check_section("plant", plant_data, _load_class(PLANT_KINDS[kind]))}

    env_data = data.get("environment", {"kind": "none"})
    if not isinstance(env_data, Mapping):
        raise PresetError("[environment] must be a table")
    env_kind = env_data.get("kind", "none")
    env_classes = ENV_KINDS[kind]
    if not isinstance(env_kind, str) or env_kind not in env_classes:
        raise PresetError(
            f"environment.kind = {env_kind!r} is not one of {', '.join(env_classes)} "
            f"for a {kind} plant"
        )
    environment = {
        "kind": env_kind,
        **_check_section("environment", env_data, _load_class(env_classes[env_kind])),
    }

    hand = _check_section("hand", data.get("hand", {}), _load_class(HAND_CLASS), skip=())
    sensor = _check_section("sensor", data.get("sensor", {}), _load_class(SENSOR_CLASS), skip=())

    sc_data = data.get("scenario", {})
    if not isinstance(sc_data, Mapping):
        raise PresetError("[scenario] must be a table")
    sc_fields = {f.name: f.default for f in dataclasses.fields(Scenario)}
    sc = {}
    for key, value in sc_data.items():
        if key not in sc_fields:
            raise PresetError(f"unknown key scenario.{_shown(key)}{_nearest(key, sc_fields)}")
        sc[key] = _coerce(f"scenario.{key}", value, sc_fields[key])
    try:
        scenario = Scenario(**{k: (tuple(v) if isinstance(v, list) else v) for k, v in sc.items()})
    except (ValueError, TypeError) as exc:
        raise PresetError(f"[scenario] {exc}") from None

    preset = Preset(
        name=name,
        description=description,
        dt=float(dt),
        variant=variant,
        compare=tuple(compare),
        retune=retune,
        gains=gains,
        virtual_object=vo,
        plant=plant,
        environment=environment,
        hand=hand,
        sensor=sensor,
        scenario=scenario,
        uncertainty=check_uncertainty(data.get("uncertainty", {}), plant, environment,
                                      scenario, "uncertainty."),
    )
    _check_dof(preset)
    _check_ranges(data)
    _check_q0(preset)
    if vo.space == "task" and (plant["kind"] != "arm" or plant.get("mode") == "base_joint"):
        raise PresetError('virtual_object.space = "task" needs an arm plant with every joint '
                          'moving (plant.kind = "arm", mode = "joint_space")')
    return preset


# --------------------------------------------------------------------------------------
# [uncertainty]: ranges over the plant and its environment (robust, tune)
# --------------------------------------------------------------------------------------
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
    "hand_period": ("scale on the scripted hand's period", "×", 0.0, True),
    "hand_amplitude": ("scale on the scripted hand's amplitude", "×", 0.0, False),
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


def _check_dof(preset: Preset) -> None:
    """Per-joint lists must have one value per servo coordinate."""
    n = None
    per_joint = {f"controller.{k}": v for k, v in preset.gains.as_dict().items()}
    per_joint.update(
        {"virtual_object.m": preset.virtual_object.m, "virtual_object.b": preset.virtual_object.b}
    )
    if preset.virtual_object.v_max is not None:
        per_joint["virtual_object.v_max"] = preset.virtual_object.v_max
    lengths = {k: np.size(v) for k, v in per_joint.items() if np.ndim(v) > 0}
    if not lengths:
        return
    n = preset.dof
    for key, size in lengths.items():
        if size != n:
            raise PresetError(f"{key} has {size} values but the plant has {n} joints")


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


def _check_q0(preset: Preset) -> None:
    """An arm's q0: one angle per joint, within the robot's joint limits."""
    q0 = preset.plant.get("q0") if preset.plant.get("kind") == "arm" else None
    if q0 is None:
        return
    from plants.arm import load_robot

    model = load_robot(preset.plant.get("robot", "ur5"))[0]
    q = np.asarray(q0, float).reshape(-1)
    if q.size != model.nv:
        raise PresetError(f"plant.q0 has {q.size} values but the robot has {model.nv} joints")
    lo, hi = np.asarray(model.lowerPositionLimit, float), np.asarray(model.upperPositionLimit)
    bad = np.flatnonzero((q < lo - 1e-9) | (q > hi + 1e-9))
    if bad.size:
        j = int(bad[0])
        raise PresetError(f"plant.q0[{j}] = {q[j]:g} is outside joint {j + 1}'s limits "
                          f"[{lo[j]:g}, {hi[j]:g}] rad")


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


def parse_preset(text: str | bytes, source: str = "<upload>") -> Preset:
    """Parse and validate TOML text. Raises :class:`PresetError` with a one-line message."""
    if isinstance(text, bytes):
        if len(text) > MAX_PRESET_BYTES:
            raise PresetError(f"{source}: file is larger than {MAX_PRESET_BYTES // 1024} KiB")
        try:
            text = text.decode("utf-8")
        except UnicodeDecodeError:
            raise PresetError(f"{source}: not a UTF-8 text file") from None
    try:
        _check_nesting(text)
        data = tomllib.loads(text)
    except PresetError as exc:
        raise PresetError(f"{source}: {exc}") from None
    except RecursionError:  # the depth check is exact for TOML; this is its backstop
        raise PresetError(f"{source}: nested too deeply") from None
    except tomllib.TOMLDecodeError as exc:
        raise PresetError(f"{source}: not valid TOML: {exc}") from None
    return preset_from_dict(data, source)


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


def preset_to_toml(preset: Preset) -> str:
    """Export: TOML text such that ``parse_preset(preset_to_toml(p)) == p``."""
    return tomli_w.dumps(_drop_none(preset.to_dict()))


def schema_text() -> str:
    """Human-readable listing of every section's keys and defaults (``preset schema``)."""
    lines = ["top level: name, description, dt (0 < dt <= 0.1 s)"]
    lines.append(
        "[controller] variant ("
        + "|".join(VARIANTS)
        + "), compare (list of 1-3 variants), retune (" + "|".join(RETUNE_MODES) + "), "
        + ", ".join(f"{k} {r} {u}" for k, (r, u) in GAIN_FIELDS.items())
    )
    lines.append(
        "[virtual_object] m (0, inf) kg, b [0, inf) N·s/m, limits (" + "|".join(VO_LIMITS)
        + "; the arm's URDF limits on the virtual object), space (" + "|".join(VO_SPACES)
        + "), m_t (0, inf) kg, b_t [0, inf) N·s/m, m_r (0, inf) kg·m², b_r [0, inf) "
        "N·m·s/rad (task space; 1 or 3 numbers each), grasp_offset [x, y, z] m"
        + ", v_max (0, inf) rad/s (speed limit instead of the URDF's)"
    )
    for kind, spec in PLANT_KINDS.items():
        lines.append(f'[plant] kind = "{kind}": ' + _fields_text(spec))
        for env, espec in ENV_KINDS[kind].items():
            lines.append(f'[environment] kind = "{env}" ({kind}): ' + _fields_text(espec))
    lines.append("[hand] " + _fields_text(HAND_CLASS))
    lines.append("[sensor] " + _fields_text(SENSOR_CLASS))
    lines.append(
        "[scenario] " + ", ".join(f"{f.name} = {f.default!r}" for f in dataclasses.fields(Scenario))
    )
    for kind, table in (("joint1dof", UNCERTAINTY_1DOF), ("arm", UNCERTAINTY_ARM)):
        lines.append(f"[uncertainty] ({kind}) name = [lo, hi]: "
                     + ", ".join(f"{k} [{u}]" for k, (_, u, _, _) in table.items()))
    return "\n".join(lines)


def _fields_text(spec: tuple[str, str]) -> str:
    try:
        fields = _signature_fields(_load_class(spec))
    except Exception as exc:  # noqa: BLE001 - schema listing must not crash
        return f"(unavailable: {exc})"
    return ", ".join(f"{k} = {v!r}" for k, v in fields.items()) or "(no parameters)"


# --------------------------------------------------------------------------------------
# Building what a preset describes
# --------------------------------------------------------------------------------------
#: Per-joint plant values that are the robot's own: taken from the new robot's defaults.
ROBOT_SPECIFIC_PLANT_KEYS = ("q0", "tool_frame")


def _fit_per_joint(value, dof: int):
    """A per-joint value fitted to ``dof`` joints: padded with its last entry, or cut."""
    if value is None or np.ndim(value) == 0:
        return value
    a = np.ravel(np.asarray(value, dtype=float))
    if a.size == dof:
        return a
    return np.concatenate([a, np.full(max(0, dof - a.size), a[-1])])[:dof]


def for_robot(preset: Preset, robot: str | None = None, tool_frame: str | None = None) -> Preset:
    """``preset`` as it runs on ``robot``'s arm: the one translation every app path uses.

    * a ``joint1dof`` preset (Exp. I-III) becomes the arm's base-joint mode
      (:func:`app.io.base_joint.to_arm_preset`; ``robot`` default ``ur5``);
    * an arm preset for another robot gets that robot: its joint-specific values (``q0``,
      ``tool_frame``) are dropped so the robot's own defaults apply, and every other
      per-joint value (gains, virtual object, friction, inertia) is fitted to the robot's
      joint count (padded with the last joint's value, or cut);
    * on a robot file (URDF / MJCF, :mod:`plants.robots`) the gains follow
      :mod:`app.io.robot_gains`'s inertia rule, and the preset robot's friction
      and armature are dropped (the file's own apply);
    * an arm preset for ``robot`` (or ``robot`` None) is returned unchanged;
    * ``tool_frame`` (``--tool-frame``), if given, is set in ``[plant]`` in every case.

    Raises :class:`PresetError` (one line) when the robot cannot be loaded.
    """
    if tool_frame is not None:
        fitted = for_robot(preset, robot)
        plant = {**fitted.plant, "tool_frame": tool_frame}
        return preset_from_dict({**fitted.to_dict(), "plant": plant},
                                source=f"{fitted.name} with tool frame {tool_frame}")
    if preset.plant.get("kind") != "arm":
        from app.io.base_joint import to_arm_preset

        return to_arm_preset(preset, robot or "ur5")
    if robot is None or robot == preset.plant.get("robot", "ur5"):
        return preset
    from plants.arm import load_robot
    from plants.robots import is_robot_file

    try:
        model = load_robot(robot)[0]
    except Exception as exc:  # noqa: BLE001 - one line for the user, whatever the loader says
        raise PresetError(f"robot {robot!r} cannot be loaded: {exc}") from None
    base_joint = preset.plant.get("mode", "joint_space") == "base_joint"
    dof = 1 if base_joint else int(model.nv)
    plant = {k: v for k, v in preset.plant.items() if k not in ROBOT_SPECIFIC_PLANT_KEYS}
    plant["robot"] = robot
    if is_robot_file(robot):
        from app.io import robot_gains

        plant = {k: v for k, v in plant.items() if k not in robot_gains.PRESET_ROBOT_KEYS}
    for key in ("coulomb", "viscous", "rotor_inertia", "armature"):
        if np.ndim(plant.get(key)) == 1:
            plant[key] = [float(x) for x in _fit_per_joint(plant[key], int(model.nv))]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        gains = Gains(**{n: _fit_per_joint(getattr(preset.gains, n), dof) for n in GAIN_FIELDS})
    vo = dataclasses.replace(preset.virtual_object, m=_fit_per_joint(preset.virtual_object.m, dof),
                             b=_fit_per_joint(preset.virtual_object.b, dof),
                             v_max=_fit_per_joint(preset.virtual_object.v_max, dof))
    if is_robot_file(robot):
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                gains = robot_gains.fit_gains(preset.plant, plant, gains, dof)
        except Exception as exc:  # noqa: BLE001 - one line for the user
            raise PresetError(f"robot {robot!r}: {exc}") from None
    fitted = dataclasses.replace(preset, plant=plant, gains=gains, virtual_object=vo)
    return preset_from_dict(fitted.to_dict(), source=f"{preset.name} on {robot}")


def build_environment(preset: Preset):
    """The contact environment object of the preset."""
    env = dict(preset.environment)
    kind = env.pop("kind")
    cls = _load_class(ENV_KINDS[preset.plant["kind"]][kind])
    return _instantiate(cls, env)


def build_plant(preset: Preset):
    """The plant of the preset, with its environment, hand and sensor (not yet reset)."""
    from plants.hand import HandParams
    from plants.sensor import ForceSensor, SensorParams

    params = dict(preset.plant)
    kind = params.pop("kind")
    cls = _load_class(PLANT_KINDS[kind])
    plant_params = _instantiate(cls, params)
    sensor = ForceSensor(_instantiate(SensorParams, preset.sensor), preset.dt)
    hand_params = _instantiate(HandParams, preset.hand)
    environment = build_environment(preset)
    if kind == "joint1dof":
        from plants.hand import SpringHand1D
        from plants.joint1dof import Joint1DOF

        return Joint1DOF(
            plant_params,
            environment=environment,
            sensor=sensor,
            hand=SpringHand1D(hand_params),
            dt=preset.dt,
        )
    from plants.arm import Arm
    from plants.hand import SpringHand

    return Arm(
        plant_params,
        dt=preset.dt,
        environment=environment,
        hand=SpringHand(hand_params),
        sensor=sensor,
    )


def build_lanes(preset: Preset, variants=None, dt: float | None = None):
    """One :class:`app.run.loop.Lane` per variant (default: the preset's ``compare`` list).

    Every lane gets its own plant, servo and virtual object, all with the preset's values.
    """
    from app.run.loop import Lane
    from controllers import LABELS, Admittance, make_controller

    if dt is not None and dt != preset.dt:
        preset = preset.replace(dt=dt)
    variants = tuple(variants) if variants is not None else preset.compare
    lanes = []
    for variant in variants:
        plant = build_plant(preset)
        place_at_start(preset, plant)
        dof = plant.dof
        servo = make_controller(variant, preset.gains, preset.dt, dof, retune=preset.retune)
        if preset.virtual_object.space == "task":
            lanes.append(_task_lane(preset, variant, servo, plant))
            continue
        adm = Admittance(preset.virtual_object.m, preset.virtual_object.b, preset.dt, dof)
        lane_cls = Lane
        if preset.plant["kind"] == "arm":
            from app.run.arm_lanes import ArmLane as lane_cls  # fused joint-space kernel, same laws
        lane = lane_cls(LABELS[variant], servo, adm, plant, preset.scenario.f_d_schedule())
        if preset.plant["kind"] == "arm":
            lane.urdf_limits = preset.virtual_object.limits == "urdf"
            lane.v_max = preset.virtual_object.v_max
        lanes.append(lane)
    return lanes


def _task_lane(preset: Preset, variant: str, servo, plant):
    """A :class:`app.run.task_space.TaskSpaceLane` for ``virtual_object.space = "task"``."""
    from app.run.task_ik import DifferentialIK
    from app.run.task_space import TaskSpaceLane, _warm_up
    from controllers import LABELS

    obj = preset.virtual_object.task_object
    if getattr(plant, "backend", None) == "numba":
        _warm_up()
    ik = DifferentialIK(plant.model, plant.tool_frame_id, preset.dt)
    return TaskSpaceLane(LABELS[variant], servo, obj.admittance(preset.dt), plant,
                         preset.scenario.f_d_schedule(), ik=ik, grasp_offset=obj.grasp_offset)


def start_position(preset: Preset, environment) -> float:
    """Where a 1-DOF robot starts [m]: ``start_gap`` off the surface, or at rest pressing
    it with ``start_force`` (0: just touching). Free space: 0."""
    from plants.contact import RubberSheet, Wall

    sc = preset.scenario
    if isinstance(environment, Wall):
        if sc.start_gap > 0:
            return environment.surface + sc.start_gap
        return environment.surface - sc.start_force / environment.stiffness
    if isinstance(environment, RubberSheet):
        if sc.start_gap > 0:
            return environment.surface + sc.start_gap
        return environment.surface - environment.indentation_for(sc.start_force)
    return 0.0


def place_at_start(preset: Preset, plant) -> None:
    """Reset ``plant`` at rest at the scenario's start state."""
    if preset.plant["kind"] == "joint1dof":
        plant.reset(start_position(preset, plant.environment))
    else:
        plant.reset()


def hand_motion(preset: Preset, plant):
    """The scripted hand of the scenario for ``plant`` (an object with ``target(t)``), or None.

    The motion is centred on where the plant's tool starts, so each lane's hand moves
    relative to its own robot.
    """
    from plants.hand import BackAndForth, Circle

    sc = preset.scenario
    if sc.hand_motion == "none":
        return None
    if preset.plant["kind"] == "joint1dof":
        if sc.hand_motion != "back_and_forth":
            raise PresetError("scenario.hand_motion = 'circle' needs an arm plant")
        return BackAndForth(
            sc.hand_amplitude,
            sc.hand_frequency,
            sc.hand_fade_in,
            center=float(plant.position_scalar()),
        )
    home = np.asarray(plant.tool_position(), dtype=float).copy()
    if sc.hand_motion == "circle":
        period = 1.0 / sc.hand_frequency if sc.hand_frequency > 0 else 1e9
        return Circle(
            center=tuple(home),
            radius=sc.hand_amplitude,
            period=period,
            normal=sc.hand_normal,
            fade_in=sc.hand_fade_in,
        )
    return _Line(
        home,
        np.asarray(sc.hand_axis) / np.linalg.norm(sc.hand_axis),
        BackAndForth(sc.hand_amplitude, sc.hand_frequency, sc.hand_fade_in),
    )


class _Line:
    """A 1-D motion along ``axis`` through ``home`` (back and forth for an arm's hand)."""

    def __init__(self, home: np.ndarray, axis: np.ndarray, motion) -> None:
        self.home, self.axis, self.motion = home, axis, motion

    def target(self, t: float) -> np.ndarray:
        return self.home + self.axis * self.motion.target(t)


def scenario_driver(preset: Preset, lanes) -> Callable[[float, int], None] | None:
    """``before_step(t, k)`` for :func:`app.run.loop.run` that moves every lane's scripted hand."""
    motions = [(lane.plant, hand_motion(preset, lane.plant)) for lane in lanes]
    motions = [(plant, m) for plant, m in motions if m is not None]
    if not motions:
        return None

    def before_step(t: float, k: int) -> None:
        for plant, motion in motions:
            plant.hand_target = motion.target(t)

    return before_step
