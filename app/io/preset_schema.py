"""The :class:`Preset`: validated from plain data (:func:`preset_from_dict`), read from and
written to TOML text (:func:`parse_preset`, :func:`preset_to_toml`), and the listing of
every key (:func:`schema_text`). The file format is described in :mod:`app.io.presets`.
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from typing import Any, Mapping

import numpy as np

from controllers import GAIN_FIELDS, RETUNE_MODES, VARIANTS, GainError, Gains

try:  # Python 3.11+
    import tomllib
except ModuleNotFoundError:  # pragma: no cover
    import tomli as tomllib  # type: ignore[no-redef]

import tomli_w

from app.io.preset_bounds import _check_limits, _check_nesting, _check_ranges
from app.io.preset_fields import (
    ENV_KINDS,
    HAND_CLASS,
    MAX_PRESET_BYTES,
    PLANT_KINDS,
    SENSOR_CLASS,
    VO_LIMITS,
    VO_SPACES,
    PresetError,
    Scenario,
    VirtualObject,
    _check_section,
    _coerce,
    _load_class,
    _nearest,
    _shown,
    _signature_fields,
)
from app.io.preset_uncertainty import UNCERTAINTY_1DOF, UNCERTAINTY_ARM, check_uncertainty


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
