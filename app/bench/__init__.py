"""``psmc-tuner bench``: every performance figure in one run, grouped by section.

- :mod:`app.bench.rows`: :class:`Row`, one line of the table.
- :mod:`app.bench.runner`: sections (:func:`register`), timing helpers, the table, ``main``.
- :mod:`app.bench.core`: the control laws and the 1-DOF closed loop.
- :mod:`app.bench.arm`: the arm's step against pinocchio's ``aba``, lanes, numba compile.
- :mod:`app.bench.server`: the serve loop, scene and plots.
- :mod:`app.bench.traces`: what live rerun logging costs (``measure_log_block``, ...).
- :mod:`app.bench.soak`: ``--soak SECONDS``, the memory of a real serve process over minutes.
"""

from app.bench.runner import SECTIONS, BenchContext, Row, format_table, main, register, run_sections

__all__ = ["SECTIONS", "BenchContext", "Row", "format_table", "main", "register", "run_sections"]
