"""Starting gains for a robot loaded from a file (no preset of its own): one rule.

A preset's per-joint gains were tuned for its own robot (Table I's values on the UR5 in the
shipped presets). On a robot file (:mod:`plants.robots`) joint ``i`` takes the preset's
joint ``j = min(i, n_preset - 1)`` (as :func:`app.io.presets.for_robot` pads per-joint
values), scaled by the ratio of the two joints' inertias at their start configurations::

    r_i = max(I_new,i, I_FLOOR) / I_preset,j        I = diag M(q0), armature included

    K, B, L, M  ->  r_i · (the preset's)
    F           ->  max(r_i F_j,  (F_j / Fc_preset,j) · Fc_new,i)

* K, B, L, M and F scale with the inertia, so the servo keeps the preset's time
  constants and its accelerations at the bound F; F is raised where needed to keep the
  preset's ratio of F to the joint's Coulomb friction Fc (a file's friction, zero unless
  given: a bound below the friction would not move the joint at all);
* kept: H and J (time constants, s and s²) and the virtual object (m, b, ``v_max``): it
  is what the user's hand feels, not a property of the robot (scaled down with a light
  robot's inertia, its response to the hand's own damping force runs it off at
  ``v_max``).

``I_FLOOR`` (1e-3 kg·m², or kg on a prismatic joint) keeps a nearly massless last link
from getting zero gains. The plant's friction and armature of the preset's robot are
dropped (a file's own, zero unless given: :mod:`plants.robots`), and so are ``q0`` and
``tool_frame``.
"""

from __future__ import annotations

import dataclasses

import numpy as np

#: Smallest joint inertia the rule uses [kg·m² or kg].
I_FLOOR = 1e-3
#: Gains scaled by the inertia ratio (F: with the friction floor).
SCALED_GAINS = ("K", "B", "L", "M", "F")
#: Plant keys that describe the preset's robot and not a robot file.
PRESET_ROBOT_KEYS = ("coulomb", "viscous", "rotor_inertia", "armature", "gear_ratio")


def _arm(plant: dict):
    from plants.arm import Arm, ArmParams

    keys = {f.name for f in dataclasses.fields(ArmParams)}
    params = {k: v for k, v in plant.items() if k in keys}
    params.update(mode="joint_space", ground=False)
    return Arm(ArmParams(**params), backend="numpy")


def joint_inertia(plant: dict) -> np.ndarray:
    """``diag M(q0)`` [kg·m²] (armature included) of a ``[plant]`` table's arm, all joints."""
    return np.diag(_arm(plant).mass_matrix()).copy()


def fit_gains(preset_plant: dict, robot_plant: dict, gains, dof: int):
    """``gains`` (already fitted to ``dof`` joints) by the rule of the module docstring,
    from the preset's ``[plant]`` to the robot file's."""
    ref, new = _arm(preset_plant), _arm(robot_plant)
    I_ref, I_new = np.diag(ref.mass_matrix()), np.diag(new.mass_matrix())
    j = np.minimum(np.arange(dof), I_ref.size - 1)
    r = np.maximum(I_new[:dof], I_FLOOR) / I_ref[j]
    scaled = {n: _per_joint(getattr(gains, n), dof) * r for n in SCALED_GAINS}
    F_ref = _per_joint(gains.F, dof)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(ref.coulomb[j] > 0, F_ref / ref.coulomb[j], 0.0)
    scaled["F"] = np.maximum(scaled["F"], ratio * new.coulomb[:dof])
    return gains.replace(**scaled)


def _per_joint(value, dof: int) -> np.ndarray:
    return np.array(np.broadcast_to(np.asarray(value, float), (dof,)))
