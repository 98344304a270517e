"""The one base of every error psmc-tuner shows a user: :class:`PsmcError`.

``except PsmcError`` catches any of them: a bad gain (:class:`controllers.GainError`), a bad
preset (``app.io.presets.PresetError``), a plant's bad parameter (``plants.arm.ArmParamError``
and its siblings), a value typed into the panel (``app.sim.clock.SimInputError``), a
diverged lane, rerun that cannot start, and the others. Each error also keeps the built-in base
it had (``ValueError`` for a bad value, ``RuntimeError`` for a state), so existing
``except ValueError`` clauses catch what they caught before.

This module is the lowest layer and imports nothing, so ``controllers/``, ``plants/`` and
``app/`` can all derive from it.
"""

from __future__ import annotations


class PsmcError(Exception):
    """Base of psmc-tuner's errors; its message is meant for the user, on one line."""
