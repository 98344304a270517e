"""Task-space contact for the arm: a plane wall and a vertical pole, penalty contact.

Every environment has ``force(x, v) -> f_env`` (3,) [N]: the force from the robot TO the
environment (docs/errata.md's sign) for the tool point at ``x`` [m] moving at ``v`` [m/s]. The arm
applies ``−f_env`` to itself through ``J(q)ᵀ`` and adds ``f_env`` to the sensor reading.

Penalty law along the contact normal ``n`` (pointing from the surface into free space),
with indentation ``δ = −n·(x − surface) ≥ 0`` and approach speed ``−n·v``::

    N = max(0, φ(δ) + d (−n·v))       (unilateral: the surface never pulls)
    f_env = −N n

``φ(δ) = k δ`` for ``law = "linear"`` (the "almost rigid" aluminium pole, Sec. V-A), or the
rubber sheet's fit of Fig. 4(b), ``φ(δ) = 7.02e7 δ^3.28 + 600 δ`` (docs/errata.md), for
``law = "rubber"`` (``stiffness`` is then unused).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from controllers.errors import PsmcError

from .validate import check_number

LAWS = ("linear", "rubber")
RUBBER_C3, RUBBER_EXPONENT, RUBBER_C1 = 7.02e7, 3.28, 600.0


class TaskEnvError(PsmcError, ValueError):
    """An environment parameter is out of its allowed range (the message names it)."""


def _check(name: str, value, low: float = 0.0, strict: bool = False) -> float:
    return check_number(name, value, low, strict, TaskEnvError)


def _vec3(name: str, value) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise TaskEnvError(f"{name} must be 3 numbers, got {value!r}") from None
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise TaskEnvError(f"{name} must be 3 finite numbers, got {value!r}")
    return arr


def _penetration_force(law: str, stiffness: float, depth: float) -> float:
    if law == "rubber":
        return RUBBER_C3 * depth**RUBBER_EXPONENT + RUBBER_C1 * depth
    return stiffness * depth


_ZERO3 = np.zeros(3)
_ZERO3.setflags(write=False)


@dataclasses.dataclass(frozen=True)
class NoContact:
    """Free space: ``f_env = 0``."""

    def force(self, x, v) -> np.ndarray:
        """Always zero (3,)."""
        return _ZERO3


@dataclasses.dataclass(frozen=True, eq=False)
class PlaneWall:
    """An infinite plane through ``point`` with outward ``normal``; the free side is +normal.

    Attributes:
        point: a point on the surface (3,) [m].
        normal: outward normal (3,), need not be unit.
        stiffness: k [N/m] of the linear law, > 0.
        damping: d [N·s/m], >= 0 (acts only while in contact and only pushing).
        law: ``"linear"`` or ``"rubber"``.
    """

    point: tuple = (0.6, 0.0, 0.0)
    normal: tuple = (0.0, 0.0, 1.0)
    stiffness: float = 2e4
    damping: float = 50.0
    law: str = "linear"

    def __post_init__(self) -> None:
        p = _vec3("point", self.point)
        n = _vec3("normal", self.normal)
        norm = float(np.linalg.norm(n))
        if norm == 0.0:
            raise TaskEnvError("normal must not be the zero vector")
        if self.law not in LAWS:
            raise TaskEnvError(f"law = {self.law!r}; allowed: {', '.join(LAWS)}")
        object.__setattr__(self, "stiffness", _check("stiffness", self.stiffness, strict=True))
        object.__setattr__(self, "damping", _check("damping", self.damping))
        object.__setattr__(self, "point", tuple(float(c) for c in p))
        object.__setattr__(self, "normal", tuple(float(c) for c in n / norm))
        object.__setattr__(self, "_p", p)
        object.__setattr__(self, "_n", n / norm)

    def depth(self, x) -> float:
        """Indentation δ [m] (negative: distance in free space)."""
        return -float(self._n @ (np.asarray(x, float) - self._p))  # type: ignore[attr-defined]

    def force(self, x, v) -> np.ndarray:
        """``f_env`` (3,) [N], robot -> wall."""
        n = self._n  # type: ignore[attr-defined]
        delta = -float(n @ (x - self._p))  # type: ignore[attr-defined]
        if delta <= 0.0:
            return _ZERO3
        push = _penetration_force(self.law, self.stiffness, delta) - self.damping * float(n @ v)
        return -push * n if push > 0.0 else _ZERO3


@dataclasses.dataclass(frozen=True, eq=False)
class Pole:
    """A vertical cylinder (axis parallel to z) from ``z_min`` to ``z_max``.

    The tool point is a sphere of radius ``tool_radius`` (the bolt head of Fig. 3), so
    contact starts at a distance ``radius + tool_radius`` from the axis.

    Attributes:
        center: (x, y) of the axis [m].
        radius: pole radius [m], > 0.
        z_min, z_max: vertical extent [m].
        tool_radius: radius of the tool point [m], >= 0.
        stiffness: k [N/m] of the linear law, > 0.
        damping: d [N·s/m], >= 0.
        law: ``"linear"`` or ``"rubber"`` (a rubber sheet wrapped round the pole).
    """

    center: tuple = (0.6, 0.25)
    radius: float = 0.02
    z_min: float = -1.0
    z_max: float = 2.0
    tool_radius: float = 0.01
    stiffness: float = 2e4
    damping: float = 50.0
    law: str = "linear"

    def __post_init__(self) -> None:
        try:
            c = np.asarray(self.center, dtype=float)
        except (TypeError, ValueError):
            raise TaskEnvError(f"center must be 2 numbers, got {self.center!r}") from None
        if c.shape != (2,) or not np.all(np.isfinite(c)):
            raise TaskEnvError(f"center must be 2 finite numbers (x, y), got {self.center!r}")
        if self.law not in LAWS:
            raise TaskEnvError(f"law = {self.law!r}; allowed: {', '.join(LAWS)}")
        object.__setattr__(self, "radius", _check("radius", self.radius, strict=True))
        object.__setattr__(self, "tool_radius", _check("tool_radius", self.tool_radius))
        zmin = float(self.z_min)
        zmax = float(self.z_max)
        if not (math.isfinite(zmin) and math.isfinite(zmax)) or zmax <= zmin:
            raise TaskEnvError(
                f"z_max = {self.z_max!r} must be finite and > z_min = {self.z_min!r}"
            )
        object.__setattr__(self, "z_min", zmin)
        object.__setattr__(self, "z_max", zmax)
        object.__setattr__(self, "stiffness", _check("stiffness", self.stiffness, strict=True))
        object.__setattr__(self, "damping", _check("damping", self.damping))
        object.__setattr__(self, "center", (float(c[0]), float(c[1])))

    def depth(self, x) -> float:
        """Indentation δ [m] of the tool sphere into the pole (negative: gap)."""
        dx, dy = float(x[0]) - self.center[0], float(x[1]) - self.center[1]
        return self.radius + self.tool_radius - math.hypot(dx, dy)

    def force(self, x, v) -> np.ndarray:
        """``f_env`` (3,) [N], robot -> pole (horizontal: normal along the radius)."""
        z = float(x[2])
        if z < self.z_min or z > self.z_max:
            return _ZERO3
        dx, dy = float(x[0]) - self.center[0], float(x[1]) - self.center[1]
        r = math.hypot(dx, dy)
        delta = self.radius + self.tool_radius - r
        if delta <= 0.0:
            return _ZERO3
        nx, ny = (dx / r, dy / r) if r > 0.0 else (1.0, 0.0)
        approach = -(nx * float(v[0]) + ny * float(v[1]))
        push = _penetration_force(self.law, self.stiffness, delta) + self.damping * approach
        if push <= 0.0:
            return _ZERO3
        return np.array([-push * nx, -push * ny, 0.0])


def ground_plane(height: float = 0.0, stiffness: float = 2e4, damping: float = 100.0) -> PlaneWall:
    """The floor the arm stands on: a :class:`PlaneWall` at ``z = height`` facing up.

    :class:`plants.arm.Arm` meets it at the tool point (a contact the force sensor sees,
    like any environment) and at the origins of its elbow and wrist joints.
    """
    return PlaneWall(point=(0.0, 0.0, height), normal=(0.0, 0.0, 1.0), stiffness=stiffness,
                     damping=damping)


__all__ = ["LAWS", "NoContact", "PlaneWall", "Pole", "TaskEnvError", "ground_plane"]
