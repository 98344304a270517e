"""Servo gains: one frozen, validated parameter set.

Units follow the paper's 1-DOF experiments (translational along the end-effector arc);
for a rotational joint read N as N·m and m as rad (footnote 1 of the paper).
"""

from __future__ import annotations

import dataclasses
import warnings
from typing import Union

import numpy as np

from .errors import PsmcError

GainValue = Union[float, np.ndarray]

#: Allowed range and unit of each field, as shown in error messages and slider hints.
GAIN_FIELDS: dict[str, tuple[str, str]] = {
    "K": ("[0, inf)", "N/m, P gain"),
    "B": ("[0, inf)", "N·s/m, D gain"),
    "L": ("[0, inf)", "N/(m·s), I gain"),
    "M": ("[0, inf)", "kg, acceleration feedforward"),
    "H": ("[0, inf)", "s, sliding-surface time constant"),
    "J": ("[0, inf)", "s², sliding-surface second-order term"),
    "F": ("(0, inf)", "N, actuator force bound"),
}


class GainError(PsmcError, ValueError):
    """A gain, a sample time or a virtual-object parameter is out of its allowed range."""


class GainWarning(UserWarning):
    """A gain is allowed but known to behave badly (J > H²/4 overshoots, Sec. IV-C)."""


def _shown(value) -> str:
    """``value`` for a one-line message (a numpy array's repr wraps at 75 characters)."""
    return repr(value.tolist()) if isinstance(value, np.ndarray) else repr(value)


def check_value(name: str, value, *, low: float = 0.0, strict: bool = False) -> GainValue:
    """Return ``value`` as a float or float array; raise :class:`GainError` if out of range.

    Args:
        name: field name used in the message.
        value: scalar or array-like.
        low: lower bound.
        strict: if True the bound is exclusive (``value > low``).
    """
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise GainError(f"{name} must be a number or a list of numbers, got {value!r}") from None
    rng = f"({low:g}, inf)" if strict else f"[{low:g}, inf)"
    if not np.all(np.isfinite(arr)):
        raise GainError(f"{name} must be finite, got {_shown(value)}; allowed range {rng}")
    bad = arr <= low if strict else arr < low
    if np.any(bad):
        raise GainError(f"{name} = {_shown(value)} is out of range; allowed range {rng}")
    if arr.ndim == 0:
        return float(arr)
    arr = arr.copy()
    arr.setflags(write=False)
    return arr


def check_dt(dt) -> float:
    """Validate the sample time T in seconds (must be finite and > 0)."""
    value = check_value("dt", dt, strict=True)
    if not isinstance(value, float):
        raise GainError(f"dt must be a single number, got {dt!r}")
    return value


@dataclasses.dataclass(frozen=True, eq=False)
class Gains:
    """Gains of the PSMC2 family (36) and of saturated PID (7).

    Each field is a scalar or an array that broadcasts against the servo state
    (``(dof,)`` per joint, ``(batch, dof)`` or ``(batch, 1)`` per parameter set).

    Attributes:
        K: P gain in [N/m].
        B: D gain in [N·s/m].
        L: I gain in [N/(m·s)].
        M: acceleration-feedforward mass in [kg] (0 disables AFF).
        H: first-order time constant of the sliding surface (16) in [s].
        J: second-order coefficient of the sliding surface (16) in [s²]; the return to
            the sliding mode is overdamped iff ``J <= H²/4``.
        F: actuator force bound in [N]; ``|τ| <= F`` always.
    """

    K: GainValue = 60000.0
    B: GainValue = 1000.0
    L: GainValue = 90000.0
    M: GainValue = 10.0
    H: GainValue = 0.4
    J: GainValue = 0.04
    F: GainValue = 20.0

    def __post_init__(self) -> None:
        for name in GAIN_FIELDS:
            value = check_value(name, getattr(self, name), strict=(name == "F"))
            object.__setattr__(self, name, value)
        try:
            np.broadcast_shapes(*(np.shape(getattr(self, n)) for n in GAIN_FIELDS))
        except ValueError:
            shapes = {n: np.shape(getattr(self, n)) for n in GAIN_FIELDS}
            raise GainError(f"gain shapes do not broadcast together: {shapes}") from None
        if np.any(np.asarray(self.J) > np.asarray(self.H) ** 2 / 4.0):
            warnings.warn(
                f"J = {self.J} > H²/4 = {np.asarray(self.H) ** 2 / 4.0}: the return to the "
                "sliding mode is underdamped and overshoots (paper Sec. III-D, V-C)",
                GainWarning,
                stacklevel=3,
            )

    def replace(self, **changes) -> "Gains":
        """Return a copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)

    def as_dict(self) -> dict[str, GainValue]:
        """Fields as a plain dict (arrays kept as arrays)."""
        return {n: getattr(self, n) for n in GAIN_FIELDS}

    def is_scalar(self) -> bool:
        """True if every field is a Python float."""
        return all(isinstance(getattr(self, n), float) for n in GAIN_FIELDS)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Gains):
            return NotImplemented
        return all(
            np.array_equal(np.asarray(getattr(self, n)), np.asarray(getattr(other, n)))
            for n in GAIN_FIELDS
        )

    def __repr__(self) -> str:
        def fmt(v):
            return f"{v:g}" if isinstance(v, float) else np.array2string(np.asarray(v))

        return "Gains(" + ", ".join(f"{n}={fmt(getattr(self, n))}" for n in GAIN_FIELDS) + ")"
