"""The y range of the in-page plots, computed here instead of by uPlot.

uPlot's own auto range fails on a constant or near-constant signal: after a release, when
τ settles to a value held by friction, its axis code threw ``RangeError: Invalid array
length`` (a span of a few 1e-16 gives an absurd tick count), the plot froze while its
readout moved on, and its ticks repeated one label. :func:`y_range` gives every signal a
span of at least :data:`MIN_SPAN` (in the signal's unit), padded to a tick step of 1, 2
or 5 × 10^k plus :data:`EDGE` of a step (so the outer tick labels are not cut), and keeps
the range in force while the data still fits it comfortably (viser rebuilds the chart
when its scales change: here only when the data leave the range or shrink to under a
quarter of it).
"""

from __future__ import annotations

import math
from typing import Iterable, Optional

import numpy as np

#: Smallest y span per plotted signal: τ and f in N·m (N on a 1-DOF robot), p in rad.
MIN_SPAN = {"tau": 1.0, "f": 1.0, "p": 0.02}
#: Padding above and below the data, as a fraction of its span.
PAD = 0.1
#: A range in force is kept while the data's padded span is at least this share of it.
KEEP_SHARE = 0.25
#: The range ends this many tick steps beyond the outer ticks (room for their labels).
EDGE = 0.4


def nice_step(span: float) -> float:
    """The tick step 1, 2 or 5 × 10^k closest above ``span`` / 5 (span > 0)."""
    raw = span / 5.0
    mag = 10.0 ** math.floor(math.log10(raw))
    for m in (1.0, 2.0, 5.0, 10.0):
        if m * mag >= raw * (1 - 1e-12):
            return m * mag
    return 10.0 * mag


def y_range(
    arrays: Iterable[np.ndarray], min_span: float, current: Optional[tuple] = None
) -> tuple[float, float]:
    """``(low, high)`` for the finite values of ``arrays``: padded, at least ``min_span``
    wide (and wide enough for float resolution at the data's magnitude), just past
    tick-step multiples; ``current`` is returned while it still contains the data and the data's
    padded span is at least :data:`KEEP_SHARE` of it. With no finite value: ``current``,
    or a range of ``min_span`` about 0."""
    if not min_span > 0:
        raise ValueError(f"min_span must be > 0, got {min_span!r}")
    parts = [np.asarray(a, float).ravel() for a in arrays]
    values = np.concatenate(parts) if parts else np.zeros(0)
    values = values[np.isfinite(values)]
    if values.size == 0:
        return current if current is not None else (-0.5 * min_span, 0.5 * min_span)
    lo, hi = float(values.min()), float(values.max())
    mid = 0.5 * (lo + hi)
    span = max((hi - lo) * (1.0 + 2.0 * PAD), min_span, 1e-9 * abs(mid))
    lo, hi = min(lo, mid - 0.5 * span), max(hi, mid + 0.5 * span)
    if current is not None:
        clo, chi = current
        if clo <= lo and hi <= chi and (hi - lo) >= KEEP_SHARE * (chi - clo):
            return current
    step = nice_step(hi - lo)
    # past the outer ticks by EDGE steps, so the top tick's label is not cut by the edge
    return (math.floor(lo / step) * step - EDGE * step, math.ceil(hi / step) * step + EDGE * step)


__all__ = ["EDGE", "KEEP_SHARE", "MIN_SPAN", "PAD", "nice_step", "y_range"]
