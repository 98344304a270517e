"""The one number check every plant parameter class uses (each raises its own error type),
and the ranges a parameter dataclass declares at its fields (:func:`positive`,
:func:`nonnegative`, :func:`finite`, :func:`above`), which :func:`check_fields` applies."""

from __future__ import annotations

import dataclasses
import math

#: The key of a field's ``metadata`` that holds its range, ``(low, strict)``.
RANGE = "range"


def check_number(name: str, value, low: float = 0.0, strict: bool = False,
                 error: type[ValueError] = ValueError) -> float:
    """Return ``value`` as a finite float ``>= low`` (``> low`` if ``strict``; any finite
    float if ``low`` is ``-inf``).

    Raises:
        error: with a one-line message naming ``name`` and the allowed range.
    """
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise error(f"{name} must be a number, got {value!r}") from None
    if low == -math.inf:
        if not math.isfinite(x):
            raise error(f"{name} must be finite, got {value!r}; allowed range (-inf, inf)")
        return x
    rng = f"({low:g}, inf)" if strict else f"[{low:g}, inf)"
    if not math.isfinite(x) or (x <= low if strict else x < low):
        raise error(f"{name} = {value!r} is out of range; allowed range {rng}")
    return x


def above(low: float, default: float, strict: bool = True):
    """A dataclass field with ``default`` whose value must be ``> low`` (``>= low`` unless
    ``strict``), checked by :func:`check_fields`."""
    return dataclasses.field(default=default, metadata={RANGE: (low, strict)})


def positive(default: float):
    """A dataclass field with ``default`` whose value must be > 0."""
    return above(0.0, default)


def nonnegative(default: float):
    """A dataclass field with ``default`` whose value must be >= 0."""
    return above(0.0, default, strict=False)


def finite(default: float):
    """A dataclass field with ``default`` whose value must be a finite number."""
    return above(-math.inf, default, strict=False)


def check_fields(obj, error: type[ValueError]) -> None:
    """Check each field of the (frozen) dataclass ``obj`` declared with a range against it
    (:func:`check_number`), in the order of declaration, and set it to its float.

    Raises:
        error: on the first field out of its range.
    """
    for f in dataclasses.fields(obj):
        rng = f.metadata.get(RANGE)
        if rng is not None:
            value = check_number(f.name, getattr(obj, f.name), rng[0], rng[1], error)
            object.__setattr__(obj, f.name, value)
