"""A bench row: one line of the table ``psmc-tuner bench`` prints.

Its own module so that the runner and the parts it runs (the sections, ``--soak``) can all
import it without importing each other.
"""

from __future__ import annotations

import dataclasses


@dataclasses.dataclass(frozen=True)
class Row:
    """One line of the table.

    Attributes:
        section: heading the row is printed under.
        name: what was measured.
        value: the figure, or None when it could not be measured (then ``note`` says why).
        unit: unit of ``value``, e.g. ``"µs/step"`` or ``"lane-steps/s"``.
        ratio: the figure relative to the floor (per-step costs), if meaningful.
        target: the target as text, e.g. ``"<= 3x floor"``.
        status: ``"PASS"``, ``"MISS"``, ``"n/a"`` or ``""`` (no target).
        note: anything else worth a word.
    """

    section: str
    name: str
    value: float | None
    unit: str
    ratio: float | None = None
    target: str = ""
    status: str = ""
    note: str = ""
