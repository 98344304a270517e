"""The one number check every plant parameter class uses (each raises its own error type)."""

from __future__ import annotations

import math


def check_number(name: str, value, low: float = 0.0, strict: bool = False,
                 error: type[ValueError] = ValueError) -> float:
    """Return ``value`` as a finite float ``>= low`` (``> low`` if ``strict``).

    Raises:
        error: with a one-line message naming ``name`` and the allowed range.
    """
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise error(f"{name} must be a number, got {value!r}") from None
    rng = f"({low:g}, inf)" if strict else f"[{low:g}, inf)"
    if not math.isfinite(x) or (x <= low if strict else x < low):
        raise error(f"{name} = {value!r} is out of range; allowed range {rng}")
    return x
