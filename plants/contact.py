"""Contact environments of the 1-DOF experiments (Fig. 3, Fig. 4(b)).

Sign convention (docs/errata.md): the environment lies on the **negative** side of ``p``;
``f`` is the force from the robot **to** the environment, so ``f < 0`` in contact and
``f = 0`` out of contact. Every environment is unilateral: it can push the robot but
never pull it (``f <= 0`` always).

Each environment has ``force(p, v) -> f`` for plain floats (the plant's fast path) and
``force_array`` for numpy arrays, ``surface`` [m] and ``stiffness_bound()`` [N/m], the
largest contact stiffness the plant's integrator must resolve.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from controllers.errors import PsmcError

from .validate import above, check_fields, check_number, finite, nonnegative, positive


class ContactError(PsmcError, ValueError):
    """An environment parameter is out of its allowed range."""


def _check(name: str, value, low: float = 0.0, strict: bool = False) -> float:
    return check_number(name, value, low, strict, ContactError)


@dataclasses.dataclass(frozen=True)
class NoContact:
    """Free space: ``f = 0`` everywhere (Experiment III, the hand only)."""

    surface: float = -math.inf

    def force(self, p: float, v: float) -> float:
        """Always 0 [N]."""
        return 0.0

    def force_array(self, p, v) -> np.ndarray:
        """Always 0 [N], shaped like ``p``."""
        return np.zeros_like(np.asarray(p, dtype=float))

    def in_contact(self, p: float) -> bool:
        """Never."""
        return False

    def stiffness_bound(self) -> float:
        """0 N/m: nothing to resolve."""
        return 0.0

    def damping_bound(self) -> float:
        """0 N·s/m."""
        return 0.0


@dataclasses.dataclass(frozen=True)
class Wall:
    """Linear unilateral spring-damper wall: the "almost rigid" aluminium pole of Fig. 3(b).

    With indentation ``x = surface - p`` and ``v = ṗ``, the environment pushes the robot
    with ``max(0, k x - d v)`` while ``x > 0``, so ``f = -max(0, k x - d v)``.

    The paper does not give the pole's stiffness. The default ``k = 2e5 N/m`` is what
    the contact chain bolt + force sensor + a few-centimetre aluminium pole plausibly
    gives at the end-effector (a 30 mm tube cantilevered over 0.3 m alone is ~3e5 N/m;
    the sensor and bolt are stiffer, 1e6..1e7 N/m, and in series). Against the default
    10 kg robot it makes a ~22 Hz contact mode, as stiff as 1 ms sampling can resolve
    with margin. ``d = 100 N·s/m`` gives a lightly damped contact (ζ ≈ 0.035 with 10 kg).

    Attributes:
        stiffness: k in [N/m], > 0.
        damping: d in [N·s/m], >= 0.
        surface: surface position in [m]; contact where ``p < surface``.
    """

    stiffness: float = positive(2.0e5)
    damping: float = nonnegative(100.0)
    surface: float = finite(0.0)

    def __post_init__(self) -> None:
        check_fields(self, ContactError)

    def force(self, p: float, v: float) -> float:
        """``f`` [N] (<= 0) for position ``p`` [m] and velocity ``v`` [m/s]."""
        x = self.surface - p
        if x <= 0.0:
            return 0.0
        push = self.stiffness * x - self.damping * v
        return -push if push > 0.0 else 0.0

    def force_array(self, p, v) -> np.ndarray:
        """Vectorised :meth:`force`."""
        x = self.surface - np.asarray(p, dtype=float)
        push = self.stiffness * x - self.damping * np.asarray(v, dtype=float)
        return np.where(x > 0.0, -np.maximum(push, 0.0), 0.0)

    def in_contact(self, p: float) -> bool:
        """True when the robot indents the wall."""
        return p < self.surface

    def stiffness_bound(self) -> float:
        """``k`` [N/m]."""
        return self.stiffness

    def damping_bound(self) -> float:
        """``d`` [N·s/m]."""
        return self.damping


@dataclasses.dataclass(frozen=True)
class RubberSheet:
    """The sponge-rubber sheet of Fig. 4(b): ``f = -φ(-p - 0.137)`` (docs/errata.md).

    ``φ(x) = c3 x^n + c1 x`` for indentation ``x = surface - p >= 0`` with the paper's
    fit ``c3 = 7.02e7``, ``n = 3.28``, ``c1 = 600 N/m`` and ``surface = -0.137 m``. About
    600 N/m at shallow indentation, ~1900 N/m at 5 N, ~2800 N/m at 8 N.

    The fit is quasi-static; sponge rubber is lossy, so a linear damper ``d`` is added
    (default 20 N·s/m, ζ ≈ 0.07 at the 5 N operating point against 10 kg, i.e. a loss
    factor of ~0.15 as is typical of foams). The environment never pulls:
    ``f = -max(0, φ(x) - d v)``.

    Attributes:
        surface: surface position in [m] (-0.137 in the paper); shift it to move the sheet.
        damping: d in [N·s/m], >= 0.
        c3: coefficient of the cubic-like term in [N/m^n].
        exponent: n (> 1).
        c1: linear stiffness in [N/m].
    """

    surface: float = finite(-0.137)
    damping: float = nonnegative(20.0)
    c3: float = nonnegative(7.02e7)
    exponent: float = above(1.0, 3.28)
    c1: float = nonnegative(600.0)

    def __post_init__(self) -> None:
        check_fields(self, ContactError)

    def phi(self, x: float) -> float:
        """``φ(x)`` [N] for indentation ``x`` [m] (0 for x <= 0)."""
        if x <= 0.0:
            return 0.0
        return self.c3 * x**self.exponent + self.c1 * x

    def force(self, p: float, v: float) -> float:
        """``f`` [N] (<= 0) for position ``p`` [m] and velocity ``v`` [m/s]."""
        x = self.surface - p
        if x <= 0.0:
            return 0.0
        push = self.c3 * x**self.exponent + self.c1 * x - self.damping * v
        return -push if push > 0.0 else 0.0

    def force_array(self, p, v) -> np.ndarray:
        """Vectorised :meth:`force`."""
        x = self.surface - np.asarray(p, dtype=float)
        xp = np.maximum(x, 0.0)
        push = self.c3 * xp**self.exponent + self.c1 * xp - self.damping * np.asarray(v, float)
        return np.where(x > 0.0, -np.maximum(push, 0.0), 0.0)

    def in_contact(self, p: float) -> bool:
        """True when the robot indents the sheet."""
        return p < self.surface

    def indentation_for(self, force: float) -> float:
        """Static indentation [m] at which ``φ(x) = force`` [N] (bisection; force >= 0)."""
        force = _check("force", force)
        lo, hi = 0.0, 1.0
        for _ in range(200):
            mid = 0.5 * (lo + hi)
            if self.phi(mid) < force:
                lo = mid
            else:
                hi = mid
        return 0.5 * (lo + hi)

    def stiffness_bound(self, max_force: float = 100.0) -> float:
        """``φ'`` [N/m] at the indentation where ``φ = max_force`` (100 N by default)."""
        x = self.indentation_for(max_force)
        return self.c3 * self.exponent * x ** (self.exponent - 1.0) + self.c1

    def damping_bound(self) -> float:
        """``d`` [N·s/m]."""
        return self.damping


__all__ = ["ContactError", "NoContact", "RubberSheet", "Wall"]
