"""The arm's parameters, :class:`ArmParams`, and their checks (moved from :mod:`plants.arm`).

Every field is checked when an :class:`ArmParams` is made; a bad value raises
:class:`plants.robots.ArmParamError` with a one-line message.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Optional, Sequence, Union

import numpy as np

from .robots import ArmParamError
from .validate import check_fields, check_number, nonnegative, positive

Vector = Union[float, Sequence[float]]

GRAVITY_MODES = ("compensated", "zero", "uncompensated")
MODES = ("joint_space", "base_joint")

def _per_joint(
    name: str, value, n: int, default_major: float, default_minor: float, low: float = 0.0
) -> np.ndarray:
    """Expand a scalar / sequence / None (defaults: joints 1-3 major, others minor) to (n,)."""
    if value is None:
        arr = np.array([default_major if i < 3 else default_minor for i in range(n)], float)
    else:
        try:
            arr = np.array(value, dtype=float)
        except (TypeError, ValueError):
            raise ArmParamError(
                f"{name} must be a number or a list of numbers, got {value!r}"
            ) from None
        if arr.ndim == 0:
            arr = np.full(n, float(arr))
        if arr.shape != (n,):
            raise ArmParamError(f"{name} must have {n} entries (one per joint), got {arr.shape[0]}")
    if not np.all(np.isfinite(arr)) or np.any(arr < low):
        raise ArmParamError(f"{name} = {value!r} is out of range; allowed range [{low:g}, inf)")
    return arr


def _check_scalar(name: str, value, low: float, strict: bool = False) -> float:
    return check_number(name, value, low, strict, ArmParamError)


@dataclasses.dataclass(frozen=True)
class ArmParams:
    """Parameters of :class:`Arm` (SI units, joint quantities in N·m, rad, kg·m²).

    Per-joint fields accept a scalar (all joints), a list (one per joint) or None (the
    documented default of the module docstring).

    Attributes:
        robot: example-robot-data name (``ur5``, ``ur10``, ``panda``, ...) or a URDF / MJCF
            file (:mod:`plants.robots`; a file's friction and armature are its own, zero
            unless given, instead of the defaults below).
        q0: initial configuration [rad] (None: :data:`DEFAULT_Q0` or the robot's ``q0``).
        coulomb: Coulomb friction bound F_c per joint [N·m].
        viscous: viscous friction D per joint [N·m·s/rad].
        gear_ratio: reduction ratio of every joint (armature = ratio² · rotor_inertia).
        rotor_inertia: motor rotor inertia per joint [kg·m²].
        armature: reflected inertia per joint [kg·m²]; overrides gear_ratio/rotor_inertia.
        gravity: ``"compensated"`` | ``"zero"`` | ``"uncompensated"``.
        mode: ``"joint_space"`` (all joints) | ``"base_joint"`` (joint 1 only).
        limit_stiffness: soft joint-limit spring [N·m/rad].
        limit_damping: soft joint-limit damper [N·m·s/rad] (acts only beyond a limit).
        substeps: integration substeps per sample (stiff contacts may need more).
        tool_frame: frame name of the tool point (None: :data:`TOOL_FRAMES`).
        ground: the floor the arm stands on (:func:`plants.task_env.ground_plane`): the tool
            point and the origins of the chain's joints from the third on (a UR's elbow and
            wrist) meet it through the linear penalty law of the plane wall.
        ground_height: the floor's height in the base frame [m].
        ground_stiffness: its stiffness [N/m], > 0.
        ground_damping: its damping [N·s/m], >= 0 (acts only while pressed, only pushing).
        ground_margin: the links' radius around the joint origins [m], >= 0 (the tool
            point, on the flange's face, meets the floor at 0).
        payload: a point mass at the tool point [kg], >= 0, carried by the tool frame's
            parent link: it adds to that link's inertia (pinocchio's ``model.inertias``)
            and so to ``M(q)`` and the Coriolis terms. Its weight is not in the gravity
            compensation, which knows the arm alone (``gravity = "compensated"``: the
            payload's gravity torque acts on the joints; ``"uncompensated"``: the whole
            weight does; ``"zero"``: none).
    """

    robot: str = "ur5"
    q0: Optional[tuple] = None
    coulomb: Optional[Vector] = None
    viscous: Optional[Vector] = None
    gear_ratio: float = positive(100.0)
    rotor_inertia: Optional[Vector] = None
    armature: Optional[Vector] = None
    gravity: str = "compensated"
    mode: str = "joint_space"
    limit_stiffness: float = nonnegative(2e4)
    limit_damping: float = nonnegative(200.0)
    substeps: int = 1
    tool_frame: Optional[str] = None
    ground: bool = True
    ground_height: float = 0.0
    ground_stiffness: float = positive(2e4)
    ground_damping: float = nonnegative(500.0)
    ground_margin: float = nonnegative(0.05)
    payload: float = nonnegative(0.0)

    def __post_init__(self) -> None:
        if not isinstance(self.robot, str) or not self.robot:
            raise ArmParamError(
                f"robot must be an example-robot-data name or a file, got {self.robot!r}"
            )
        if self.gravity not in GRAVITY_MODES:
            raise ArmParamError(f"gravity = {self.gravity!r}; allowed: {', '.join(GRAVITY_MODES)}")
        if self.mode not in MODES:
            raise ArmParamError(f"mode = {self.mode!r}; allowed: {', '.join(MODES)}")
        check_fields(self, ArmParamError)
        if not isinstance(self.ground, (bool, np.bool_)):
            raise ArmParamError(f"ground = {self.ground!r}; allowed: true or false")
        height = float(self.ground_height) if isinstance(self.ground_height, (int, float)) else None
        if height is None or not math.isfinite(height):
            raise ArmParamError(f"ground_height = {self.ground_height!r} must be a finite number")
        if (
            isinstance(self.substeps, bool)
            or int(self.substeps) != self.substeps
            or not (1 <= self.substeps <= 100)
        ):
            raise ArmParamError(f"substeps = {self.substeps!r}; allowed: integers in [1, 100]")
        for name in ("coulomb", "viscous", "rotor_inertia", "armature"):
            value = getattr(self, name)
            if value is not None:
                try:
                    arr = np.asarray(value, dtype=float)
                except (TypeError, ValueError):
                    raise ArmParamError(f"{name} must be a number or a list of numbers") from None
                if not np.all(np.isfinite(arr)) or np.any(arr < 0):
                    raise ArmParamError(
                        f"{name} = {value!r} is out of range; allowed range [0, inf)"
                    )
                if arr.ndim == 1:
                    object.__setattr__(self, name, tuple(float(x) for x in arr))
        if self.q0 is not None:
            arr = np.asarray(self.q0, dtype=float)
            if arr.ndim != 1 or not np.all(np.isfinite(arr)):
                raise ArmParamError(f"q0 must be a finite list of joint angles, got {self.q0!r}")
            object.__setattr__(self, "q0", tuple(float(x) for x in arr))
