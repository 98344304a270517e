"""Live parameter editing of the web app's simulation: gains, scheme, retune, compare, the
virtual object, hand, environment, ground and scenario, each changed from the next control step.

:class:`LiveEditing` is one part of :class:`app.sim.Simulation` (the state it uses is declared in
:class:`app.sim.state.SimulationState` and set by the simulation); it holds no state of its own.
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from typing import Callable, Sequence

import numpy as np

from app.io.presets import Preset, PresetError, build_environment, preset_from_dict
from app.sim.clock import SimEvent, SimInputError
from app.sim.lanes import lane_target
from app.sim.state import SimulationState
from controllers import (
    GAIN_FIELDS,
    LABELS,
    RETUNE_MODES,
    VARIANTS,
    GainError,
    Gains,
    GainWarning,
    make_controller,
)
from plants.hand import HandParams


def _check_gain_names(values) -> None:
    """GainError naming the first field of ``values`` that is not a gain (K B L M H J F)."""
    for name in values:
        if name not in GAIN_FIELDS:
            raise GainError(f"unknown gain {name!r}; gains are {', '.join(GAIN_FIELDS)}")


def _per_joint(value, dof: int) -> np.ndarray:
    return np.broadcast_to(np.asarray(value, dtype=float), (dof,)).copy()


def _numbers(values: dict) -> dict[str, float]:
    """``values`` as floats (the gain sliders' values); :class:`GainError` names the first
    that is not a number."""
    out = {}
    for name, value in values.items():
        try:
            out[name] = float(value)
        except (TypeError, ValueError):
            raise GainError(f"{name} must be a number, got {value!r}") from None
    return out


class LiveEditing(SimulationState):
    """The setters of :class:`app.sim.Simulation` (a part of it, see the module's docstring)."""

    # ------------------------------------------------------------------ controller
    def set_gains(self, joint: int | None = None, **values: float) -> Gains:
        """Change gains from the next control step, for all lanes.

        Args:
            joint: index of the servo coordinate to change, or None for all joints.
            **values: fields of :class:`controllers.Gains` (K, B, L, M, H, J, F).

        Raises:
            GainError: unknown field or value out of range (nothing is changed).
        """
        _check_gain_names(values)
        with self._lock:
            dof = self.dof
            if joint is not None and not (
                isinstance(joint, (int, np.integer)) and 0 <= joint < dof
            ):
                raise GainError(f"joint = {joint!r} is out of range; allowed range [0, {dof - 1}]")
            changes = {}
            for name, value in _numbers(values).items():
                current = getattr(self.gains, name)
                if joint is None:
                    changes[name] = value  # the same on every joint: a scalar
                else:
                    arr = _per_joint(current, dof)
                    arr[joint] = value
                    changes[name] = arr
            return self._apply_gains(self.gains.replace, changes, values)

    def _rescaled(self, name: str, current, value: float):
        """``current`` (scalar or per joint) scaled so that its largest magnitude becomes
        ``value``: the per-joint ratios are kept. All zero: the last non-zero ratios seen for
        ``name`` (else every joint gets ``value``), so going through 0 loses nothing."""
        if np.ndim(current) == 0:
            return value
        cur = np.asarray(current, dtype=float)
        ref = float(np.abs(cur).max())
        if ref > 0.0:
            profile = cur / ref
            self._profiles[name] = profile
        else:
            profile = self._profiles.get(name, np.ones_like(cur))
        return profile * value

    def rescale_gains(self, **values: float) -> Gains:
        """The "all joints" sliders: each field of every joint scaled by one factor so that
        the largest joint's value becomes the value given; per-joint ratios (Table I's
        values) are kept. A scalar field is simply set.

        Raises:
            GainError: unknown field or value out of range (nothing is changed).
        """
        _check_gain_names(values)
        with self._lock:
            changes = {}
            for name, value in _numbers(values).items():
                changes[name] = self._rescaled(name, getattr(self.gains, name), value)
            return self._apply_gains(self.gains.replace, changes, values)

    def _apply_gains(self, build, changes: dict, values) -> Gains:
        """``build(**changes)`` validated, then given to every lane (lock held)."""
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", GainWarning)
            gains = build(**changes)
            for sl in self.lanes:
                sl.lane.servo.gains = gains
        if {"H", "J"} & set(values) and caught:  # J > H²/4: said once, when H or J moves
            self.events.put(SimEvent("warning", str(caught[0].message)))
        self.gains = gains
        return gains

    def all_joints_view(self) -> dict[str, tuple[float, bool]]:
        """What the "all joints" sliders show: per field its largest magnitude over the
        joints, and whether the joints differ (``mixed``); likewise ``m`` and ``b``."""
        with self._lock:
            out = {}
            fields = [(n, getattr(self.gains, n)) for n in GAIN_FIELDS]
            fields += [("m", self.virtual_object.m), ("b", self.virtual_object.b)]
            for name, v in fields:
                a = _per_joint(v, self.dof)
                out[name] = (float(np.abs(a).max()), bool(np.ptp(a) > 0.0))
            return out

    def revert_to_preset(self) -> None:
        """Gains and virtual object back to the loaded preset's, live (the arm keeps its
        state; from the next step)."""
        with self._lock:
            p = self.loaded_preset
            dof = self.dof
            sizes = [np.size(getattr(p.gains, n)) for n in GAIN_FIELDS]
            sizes += [np.size(p.virtual_object.m), np.size(p.virtual_object.b)]
            if any(n not in (1, dof) for n in sizes):
                raise SimInputError(
                    f"preset {p.name!r} has per-joint values for another mode; load it again"
                )
            self._apply_gains(lambda: p.gains, {}, ())
            vo = dataclasses.replace(p.virtual_object, space=self.virtual_object.space)
            for sl in self.lanes:  # the mode stays: the object of the running space
                if vo.space == "task":
                    sl.lane.admittance.set_params(vo.m_t, vo.b_t, vo.m_r, vo.b_r)
                else:
                    sl.lane.admittance.set_params(vo.m, vo.b)
            self.virtual_object = vo
            self._profiles = {}

    def scale_gains(self, factor: float, fields: Sequence[str] = ("K", "B", "L", "M")) -> Gains:
        """Multiply ``fields`` of every joint by ``factor`` (> 0) (the "all joints" scale)."""
        try:
            factor = float(factor)
        except (TypeError, ValueError):
            raise GainError(f"scale must be a number, got {factor!r}") from None
        if not (math.isfinite(factor) and factor > 0):
            raise GainError(f"scale = {factor!r} is out of range; allowed range (0, inf)")
        with self._lock:
            changes = {f: np.asarray(getattr(self.gains, f)) * factor for f in fields}
            changes = {f: (float(v) if v.ndim == 0 else v) for f, v in changes.items()}
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", GainWarning)
                gains = self.gains.replace(**changes)
                for sl in self.lanes:
                    sl.lane.servo.gains = gains
            self.gains = gains
            return gains

    def joint_gains(self, joint: int = 0) -> dict[str, float]:
        """The gains of one servo coordinate as floats (what the sliders show)."""
        with self._lock:
            return {
                n: float(_per_joint(getattr(self.gains, n), self.dof)[joint]) for n in GAIN_FIELDS
            }

    def set_variant(self, variant: str) -> None:
        """Swap the servo scheme of the single lane live (the plant keeps its state)."""
        if variant not in VARIANTS:
            raise SimInputError(f"variant {variant!r} is not one of {', '.join(VARIANTS)}")
        with self._lock:
            self.variant = variant
            if self.compare:
                return
            sl = self.lanes[0]
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", GainWarning)
                servo = make_controller(variant, self.gains, self.dt, sl.plant.dof,
                                        retune=self.preset.retune)
            servo.reset(lane_target(sl.lane).copy(), sl.plant.position())
            sl.lane.servo = servo
            sl.variant, sl.name = variant, LABELS[variant]
            sl.lane.name = sl.name

    @property
    def retune(self) -> str:
        """What a live gain change does: ``"paper"`` (τ jumps) or ``"bumpless"``."""
        return self.preset.retune

    def set_retune(self, mode: str) -> None:
        """Switch the bumpless retune (controllers.retune) on or off for every lane."""
        if mode not in RETUNE_MODES:
            raise SimInputError(f"retune {mode!r} is not one of {', '.join(RETUNE_MODES)}")
        with self._lock:
            self.preset = dataclasses.replace(self.preset, retune=mode)
            for sl in self.lanes:
                sl.lane.servo.set_retune(mode)

    def set_compare(self, on: bool, variants: Sequence[str] | None = None) -> None:
        """Run three lanes side by side (``variants``, default PSMC2+AFF, PSMC+AFF, SPID+AFF)."""
        variants = tuple(variants) if variants is not None else self.compare_variants
        for v in variants:
            if v not in VARIANTS:
                raise SimInputError(f"variant {v!r} is not one of {', '.join(VARIANTS)}")
        if not 1 <= len(variants) <= 3:
            raise SimInputError("compare takes 1 to 3 variants")
        self.compare = bool(on)
        self.compare_variants = variants
        self._rebuild()

    def rescale_virtual_object(self, m=None, b=None) -> None:
        """The "all joints" m and b: every joint scaled so the largest becomes the value
        given (per-joint ratios kept, as :meth:`rescale_gains`)."""
        with self._lock:
            vo = self.virtual_object
            self.set_virtual_object(
                m=None if m is None else self._rescaled("m", vo.m, float(m)),
                b=None if b is None else self._rescaled("b", vo.b, float(b)),
            )

    def set_virtual_object(self, m=None, b=None, joint: int | None = None) -> None:
        """Virtual object mass m [kg] (> 0) and damping b [N·s/m] (≥ 0) of (6), live; with
        ``joint``, that joint's value only (the others kept, per joint)."""
        with self._lock:
            vo = self.virtual_object
            if joint is not None:
                m, b = (_joint_value(getattr(vo, k), joint, v)
                        for k, v in (("m", m), ("b", b)))
            try:
                new = dataclasses.replace(vo, m=vo.m if m is None else m,
                                          b=vo.b if b is None else b)
                if vo.space == "joint":  # in task space the joint object waits, unused
                    for sl in self.lanes:
                        sl.lane.admittance.set_params(new.m, new.b)
            except GainError:
                if vo.space == "joint":
                    for sl in self.lanes:
                        sl.lane.admittance.set_params(vo.m, vo.b)
                raise
            self.virtual_object = new

    def set_task_object(self, m_t=None, b_t=None, m_r=None, b_r=None) -> None:
        """Task-space object of (6)/(40), live: mass m_t [kg], damping b_t [N·s/m], inertia
        m_r [kg·m²], damping b_r [N·m·s/rad] (one number or 3 each; m > 0, b ≥ 0). Kept for
        task_space mode and applied at once when it runs."""
        with self._lock:
            vo = self.virtual_object
            changes = {k: v for k, v in dict(m_t=m_t, b_t=b_t, m_r=m_r, b_r=b_r).items()
                       if v is not None}
            new = dataclasses.replace(vo, **changes)  # GainError names the field
            if vo.space == "task":
                for sl in self.lanes:
                    sl.lane.admittance.set_params(new.m_t, new.b_t, new.m_r, new.b_r)
            self.virtual_object = new

    def _validated(self, section: str, values: dict) -> Preset:
        """The preset with ``section`` replaced, validated through the preset loader."""
        with self._lock:
            data = dataclasses.replace(
                self.preset,
                gains=self.gains,
                virtual_object=self.virtual_object,
                scenario=self.scenario,
            ).to_dict()
        data[section] = values
        try:
            return preset_from_dict(data, source=section)
        except PresetError as exc:
            raise SimInputError(str(exc).removeprefix(f"{section}: ")) from None

    def _set_section(self, section: str, values: dict, swap: Callable[[Preset], bool]) -> None:
        """Validate the preset with ``section`` = ``values``; apply it in place by ``swap``
        (which keeps the motion going) where every plant can, else rebuild the lanes."""
        preset = self._validated(section, values)
        with self._lock:
            if swap(preset):
                self.preset = dataclasses.replace(self.preset,
                                                  **{section: getattr(preset, section)})
                return
        self._rebuild(preset)

    def set_hand(self, **values) -> None:
        """Hand spring-damper: ``stiffness`` [N/m], ``damping`` [N·s/m], ``max_force`` [N]."""
        self._set_section("hand", {**self.preset.hand, **values}, self._swap_hand)

    def _swap_hand(self, preset: Preset) -> bool:
        """Change each plant's hand law in place (keeps the motion going)."""
        if not all(callable(getattr(sl.plant, "set_hand", None)) for sl in self.lanes):
            return False
        hp = HandParams(**preset.hand)
        for sl in self.lanes:
            sl.plant.set_hand(hp.stiffness, hp.damping, hp.max_force)
        return True

    def set_environment(self, **values) -> None:
        """Environment: ``kind`` ("none" | "wall" | "pole") and that kind's parameters."""
        env = dict(self.preset.environment)
        if "kind" in values and values["kind"] != env.get("kind"):
            env = {"kind": values["kind"]}
        env.update(values)
        self._set_section("environment", env, self._swap_environment)

    def _swap_environment(self, preset: Preset) -> bool:
        if not all(hasattr(sl.plant, "environment") for sl in self.lanes):
            return False
        for sl in self.lanes:
            sl.plant.environment = build_environment(preset)
        return True

    @property
    def ground(self) -> bool:
        """The floor contact (``[plant] ground``, on by default for an arm)."""
        return bool(self.preset.plant.get("ground", True))

    @property
    def ground_height(self) -> float:
        """The floor's height [m]."""
        return float(self.preset.plant.get("ground_height", 0.0))

    def set_ground(self, on: bool) -> None:
        """Switch the floor contact of every arm on or off, live (the arm keeps moving)."""
        on = bool(on)
        with self._lock:
            for sl in self.lanes:
                set_ground = getattr(sl.plant, "set_ground", None)
                if set_ground is None:
                    raise SimInputError("this plant has no ground contact")
                set_ground(on)
            self.preset = dataclasses.replace(self.preset, plant={**self.preset.plant,
                                                                  "ground": on})

    @property
    def environment(self) -> dict:
        """The environment section (kind and parameters)."""
        return dict(self.preset.environment)

    @property
    def hand(self) -> dict:
        """The hand section (stiffness, damping, max_force)."""
        return dict(self.preset.hand)

    def set_scenario(self, kind: str | None = None, **values) -> None:
        """Scenario: ``kind`` and fields of :class:`app.io.presets.Scenario` (f_d schedule,
        scripted hand motion); restarts the lanes from rest so the script starts at t = 0."""
        changes = dict(values)
        if kind is not None:
            changes["kind"] = kind
        try:
            scenario = dataclasses.replace(self.scenario, **changes)
        except (TypeError, ValueError) as exc:
            raise SimInputError(f"scenario: {exc}") from None
        with self._lock:
            self.scenario = scenario
            self._hand_displacement = None  # a new scenario starts with the hand let go
            schedule = scenario.f_d_schedule()
            for sl in self.lanes:
                sl.lane.f_d = schedule
            self._reset_locked()


def _joint_value(current, joint: int, value):
    """``current`` (one number, or one per joint) with ``joint``'s entry set to ``value``
    (None: unchanged; one number stays one number)."""
    if value is None:
        return None
    arr = np.array(np.asarray(current, float), copy=True)
    if arr.ndim == 0:
        return value
    arr[joint] = value
    return arr
