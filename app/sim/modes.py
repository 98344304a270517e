"""Mode translation of the web app's simulation: joint space (Exp. IV), base joint (Exp. I-III
on the arm) and task space, with the gains and virtual object carried across.

:class:`ModeSwitching` is one part of :class:`app.sim.Simulation` (the state and core methods it
uses, ``apply_preset`` and ``_rebuild`` among them, are declared in
:class:`app.sim.state.SimulationState`); it holds no state of its own.
"""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np

from app.io.presets import Preset, for_robot, list_presets, load_preset
from app.sim.clock import SimInputError
from app.sim.lanes import MODES
from app.sim.state import SimulationState
from controllers import GAIN_FIELDS, Gains, GainWarning


class ModeSwitching(SimulationState):
    """``set_mode`` of :class:`app.sim.Simulation` (a part of it, see the module's docstring)."""

    def set_mode(self, mode: str) -> None:
        """ "joint_space" (6-DOF, Exp. IV), "base_joint" (other joints locked, Exp. I-III)
        or "task_space" (6-DOF, the virtual object is the tool pose)."""
        if mode not in MODES:
            raise SimInputError(f"mode {mode!r} is not one of {', '.join(MODES)}")
        if mode == self.mode:
            return
        space = "task" if mode == "task_space" else "joint"
        plant_mode = "base_joint" if mode == "base_joint" else "joint_space"
        if self.preset.plant.get("mode", "joint_space") == plant_mode:  # only the space changes
            with self._lock:
                old_vo = self.virtual_object
                self.virtual_object = dataclasses.replace(old_vo, space=space)
            try:
                self._rebuild()
            except Exception:
                with self._lock:
                    self.virtual_object = old_vo
                raise
            return
        shipped = self._mode_preset(plant_mode)
        if shipped is not None:  # the shipped setup of that mode, same schemes and lanes
            vo = dataclasses.replace(shipped.virtual_object, space=space, **{
                k: getattr(self.virtual_object, k)
                for k in ("m_t", "b_t", "m_r", "b_r", "grasp_offset")})
            shipped = dataclasses.replace(
                shipped, variant=self.variant, compare=tuple(self.compare_variants),
                virtual_object=vo,
            )
            self.apply_preset(shipped, compare=self.compare)
            return
        preset = dataclasses.replace(self.preset, plant={**self.preset.plant, "mode": plant_mode})
        with self._lock:
            old_gains, old_vo = self.gains, self.virtual_object
            # per-joint arrays do not fit the other mode: keep the first joint's values
            self.gains = self._expand_gains(old_gains, 1)
            self.virtual_object = dataclasses.replace(
                old_vo, m=float(np.ravel(old_vo.m)[0]), b=float(np.ravel(old_vo.b)[0]),
                space=space,
                v_max=None if old_vo.v_max is None else float(np.ravel(old_vo.v_max)[0]),
            )
        try:
            self._rebuild(preset)
        except Exception:
            with self._lock:
                self.gains, self.virtual_object = old_gains, old_vo
            raise

    #: Shipped presets that set each mode up (gains in that mode's units, environment).
    MODE_PRESETS = {"joint_space": "default", "base_joint": "arm-base-joint"}

    def _mode_preset(self, mode: str) -> Preset | None:
        """The shipped preset for ``mode`` if it exists, fitted to the current robot."""
        name = self.MODE_PRESETS.get(mode)
        if name not in list_presets():
            return None
        p = load_preset(name)
        if p.plant.get("kind") != "arm" or p.plant.get("mode", "joint_space") != mode:
            return None
        return for_robot(p, self.preset.plant.get("robot", "ur5"))

    @staticmethod
    def _expand_gains(g: Gains, dof: int) -> Gains:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", GainWarning)
            return Gains(**{n: float(np.ravel(getattr(g, n))[0]) for n in GAIN_FIELDS})
