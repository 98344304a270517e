"""The experimenter's hand: a capped spring-damper from a scripted target to the tool point.

Force **on the robot** (docs/design.md, "Units and signs"):

.. math:: h = \\mathrm{cap}(K_h (x_h - x) - D_h \\dot x)

where ``x_h`` is the hand target, ``x`` and ``ẋ`` the tool point's position and velocity,
and ``cap`` limits the magnitude to ``max_force`` (a person cannot push harder). The hand
is part of what the force sensor sees: ``f_hand = -h`` is added to the reading ``f``
(robot -> environment and hand, docs/errata.md's sign), and the robot feels ``+h`` in (5).

Scripted motions (``target(t)``): :class:`BackAndForth` for Experiment III (1-DOF) and
:class:`Circle` for Experiment IV (3-D). Both fade in smoothly so the hand starts at rest.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from controllers.errors import PsmcError

from .validate import check_fields, nonnegative, positive


class HandError(PsmcError, ValueError):
    """A hand or motion parameter is out of its allowed range."""


@dataclasses.dataclass(frozen=True)
class HandParams:
    """Spring-damper hand.

    Defaults are those of Experiment III: a relaxed human arm grasping the tool is
    roughly 1000 N/m and 30 N·s/m, and a person will not push harder than ~100 N in
    this task.

    Attributes:
        stiffness: K_h in [N/m], >= 0.
        damping: D_h in [N·s/m], >= 0.
        max_force: cap on |h| in [N], > 0.
    """

    stiffness: float = nonnegative(1000.0)
    damping: float = nonnegative(30.0)
    max_force: float = positive(100.0)

    def __post_init__(self) -> None:
        check_fields(self, HandError)


class SpringHand1D:
    """1-DOF hand along the arc: ``force_on_robot(x_h, x, v)`` in plain floats."""

    def __init__(self, params: HandParams | None = None) -> None:
        self.params = params if params is not None else HandParams()
        if not isinstance(self.params, HandParams):
            raise HandError(f"params must be a HandParams, got {type(self.params).__name__}")

    def force_on_robot(self, x_h: float, x: float, v: float) -> float:
        """``h`` [N]: the hand's force on the robot (positive pushes toward +p)."""
        pr = self.params
        h = pr.stiffness * (x_h - x) - pr.damping * v
        cap = pr.max_force
        return cap if h > cap else (-cap if h < -cap else h)

    def sensor_force(self, x_h: float, x: float, v: float) -> float:
        """``f_hand = -h`` [N]: the hand's share of the sensor reading (robot -> hand)."""
        return -self.force_on_robot(x_h, x, v)


class SpringHand:
    """3-D hand at the tool point; the cap limits the norm of ``h``."""

    def __init__(self, params: HandParams | None = None) -> None:
        self.params = params if params is not None else HandParams()
        if not isinstance(self.params, HandParams):
            raise HandError(f"params must be a HandParams, got {type(self.params).__name__}")

    def force_on_robot(self, x_h, x, v) -> np.ndarray:
        """``h`` (3,) [N] on the robot from target ``x_h``, tool position ``x``, velocity ``v``."""
        pr = self.params
        h = pr.stiffness * (
            np.asarray(x_h, float) - np.asarray(x, float)
        ) - pr.damping * np.asarray(v, float)
        n = float(np.linalg.norm(h))
        if n > pr.max_force:
            h = h * (pr.max_force / n)
        return h

    def sensor_force(self, x_h, x, v) -> np.ndarray:
        """``f_hand = -h`` (3,) [N]."""
        return -self.force_on_robot(x_h, x, v)


def fade(t: float, duration: float) -> float:
    """Smooth 0 -> 1 ramp ``(1 - cos(π t / duration)) / 2`` over ``[0, duration]``."""
    if duration <= 0.0 or t >= duration:
        return 1.0
    if t <= 0.0:
        return 0.0
    return 0.5 * (1.0 - math.cos(math.pi * t / duration))


@dataclasses.dataclass(frozen=True)
class BackAndForth:
    """Experiment III's motion: ``x_h(t) = center + A w(t) sin(2π f t)``.

    ``w`` is :func:`fade` over ``fade_in`` seconds, so the hand starts at ``center`` at rest.

    Attributes:
        amplitude: A in [m] (0.1: the ±0.1 m of the brief), >= 0.
        frequency: f in [Hz] (about 1 Hz, the metronome), > 0.
        fade_in: ramp duration in [s], >= 0.
        center: position in [m] the motion is centred on.
    """

    amplitude: float = nonnegative(0.1)
    frequency: float = positive(1.0)
    fade_in: float = nonnegative(2.0)
    center: float = 0.0

    def __post_init__(self) -> None:
        check_fields(self, HandError)
        c = float(self.center)
        if not math.isfinite(c):
            raise HandError(f"center must be finite, got {self.center!r}")
        object.__setattr__(self, "center", c)

    def target(self, t: float) -> float:
        """Hand target [m] at time ``t`` [s]."""
        w = fade(t, self.fade_in)
        return self.center + self.amplitude * w * math.sin(2.0 * math.pi * self.frequency * t)


@dataclasses.dataclass(frozen=True, eq=False)
class Circle:
    """Experiment IV's motion: a circle of radius ``r w(t)`` about ``center`` in a plane.

    ``x_h(t) = center + r w(t) (cos(2π t / period + phase) u + sin(2π t / period + phase) v)``
    where ``u, v`` span the plane whose normal is ``normal``. ``w`` fades in over
    ``fade_in`` seconds so the target starts at the centre; pass ``center`` = the tool's
    start position for a start without a jump.

    Attributes:
        center: (3,) in [m].
        radius: r in [m], >= 0.
        period: time per revolution in [s], > 0.
        normal: (3,) plane normal (need not be unit; default +z: a horizontal circle).
        fade_in: ramp duration in [s], >= 0.
        phase: start angle in [rad].
    """

    center: tuple = (0.0, 0.0, 0.0)
    radius: float = nonnegative(0.1)
    period: float = positive(2.0)
    normal: tuple = (0.0, 0.0, 1.0)
    fade_in: float = nonnegative(2.0)
    phase: float = 0.0

    def __post_init__(self) -> None:
        c = np.asarray(self.center, dtype=float)
        n = np.asarray(self.normal, dtype=float)
        if c.shape != (3,) or not np.all(np.isfinite(c)):
            raise HandError(f"center must be 3 finite numbers, got {self.center!r}")
        if n.shape != (3,) or not np.all(np.isfinite(n)) or np.linalg.norm(n) == 0.0:
            raise HandError(f"normal must be 3 finite numbers, not all zero, got {self.normal!r}")
        check_fields(self, HandError)
        object.__setattr__(self, "phase", float(self.phase))
        n = n / np.linalg.norm(n)
        helper = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        u = np.cross(n, helper)
        u /= np.linalg.norm(u)
        v = np.cross(n, u)
        object.__setattr__(self, "center", tuple(float(x) for x in c))
        object.__setattr__(self, "normal", tuple(float(x) for x in n))
        object.__setattr__(self, "_c", c)
        object.__setattr__(self, "_u", u)
        object.__setattr__(self, "_v", v)

    @property
    def axes(self) -> tuple[np.ndarray, np.ndarray]:
        """The in-plane unit vectors ``(u, v)``."""
        return self._u.copy(), self._v.copy()  # type: ignore[attr-defined]

    def target(self, t: float) -> np.ndarray:
        """Hand target (3,) [m] at time ``t`` [s]."""
        w = fade(t, self.fade_in)
        th = 2.0 * math.pi * t / self.period + self.phase
        return self._c + (self.radius * w) * (math.cos(th) * self._u + math.sin(th) * self._v)  # type: ignore[attr-defined]


__all__ = [
    "BackAndForth",
    "Circle",
    "HandError",
    "HandParams",
    "SpringHand",
    "SpringHand1D",
    "fade",
]
