"""Fitting a preset to a robot (:func:`for_robot`): the one translation every app path uses.
"""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np

from app.io import robot_gains
from app.io.base_joint import to_arm_preset
from app.io.preset_fields import PresetError
from app.io.preset_schema import Preset, preset_from_dict
from controllers import GAIN_FIELDS, Gains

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
