"""The one number check every plant parameter class uses (each raises its own error type),
and :func:`check_fields`, which applies it to a dataclass's fields by their ranges."""

from __future__ import annotations

import math

#: Ranges of :func:`check_fields`, ``(low, strict)``: > 0, >= 0, any finite number.
POSITIVE = (0.0, True)
NONNEGATIVE = (0.0, False)
FINITE = (-math.inf, False)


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


def check_fields(obj, error: type[ValueError], **ranges: tuple[float, bool]) -> None:
    """Check the fields of the (frozen) dataclass ``obj`` named in ``ranges``, each against
    its ``(low, strict)`` by :func:`check_number`, in that order, and set each to its float.

    Raises:
        error: on the first field out of its range.
    """
    for name, (low, strict) in ranges.items():
        object.__setattr__(obj, name, check_number(name, getattr(obj, name), low, strict, error))
