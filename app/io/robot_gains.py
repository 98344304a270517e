"""Starting gains for a robot loaded from a file (no preset of its own): one rule.

A preset's per-joint gains were tuned for its own robot (Table I's values on the UR5 in the
shipped presets). On a robot file (:mod:`plants.robots`) joint ``i`` takes the preset's
joint ``j = min(i, n_preset - 1)`` (as :func:`app.io.presets.for_robot` pads per-joint
values) scaled by the ratio of the two joints' inertias at their start configurations::

    r_i = max(I_new,i, I_FLOOR) / I_preset,j        I = diag M(q0), armature included

* scaled by ``r_i``: K, B, L, M, F and the virtual object's m and b (every term of the
  servo and of the virtual object's law is a torque, so the closed loop keeps the
  preset's time constants, its accelerations at the bound F, and the ratio of the
  virtual object's inertia to the joint's);
* kept: H and J (time constants, s and s²) and ``v_max``.

``I_FLOOR`` (1e-3 kg·m², or kg on a prismatic joint) keeps a nearly massless last link
from getting zero gains. The plant's friction and armature of the preset's robot are
dropped (a file's own, zero unless given: :mod:`plants.robots`), and so are ``q0`` and
``tool_frame``.
"""

from __future__ import annotations

import numpy as np

#: Smallest joint inertia the rule uses [kg·m² or kg].
I_FLOOR = 1e-3
#: Gains and virtual-object fields scaled by the inertia ratio.
SCALED_GAINS = ("K", "B", "L", "M", "F")
SCALED_VO = ("m", "b")
#: Plant keys that describe the preset's robot and not a robot file.
PRESET_ROBOT_KEYS = ("coulomb", "viscous", "rotor_inertia", "armature", "gear_ratio")


def joint_inertia(plant: dict) -> np.ndarray:
    """``diag M(q0)`` [kg·m²] (armature included) of a ``[plant]`` table's arm, all joints."""
    import dataclasses

    from plants.arm import Arm, ArmParams

    keys = {f.name for f in dataclasses.fields(ArmParams)}
    params = {k: v for k, v in plant.items() if k in keys}
    params.update(mode="joint_space", ground=False)
    arm = Arm(ArmParams(**params), backend="numpy")
    return np.diag(arm.mass_matrix()).copy()


def inertia_ratios(preset_plant: dict, robot_plant: dict, dof: int) -> np.ndarray:
    """``r_i`` of the module docstring for the first ``dof`` joints of the robot file."""
    ref = joint_inertia(preset_plant)
    new = joint_inertia(robot_plant)
    j = np.minimum(np.arange(dof), ref.size - 1)
    return np.maximum(new[:dof], I_FLOOR) / ref[j]


def scale(value, r: np.ndarray) -> np.ndarray:
    """A (scalar or per-joint, already fitted) value times ``r``, per joint."""
    return np.broadcast_to(np.asarray(value, float), r.shape) * r
