"""The public face of a 1-DOF controller's scalar step, for the runners that inline it.

``step_scalar`` of :class:`controllers.psmc2.PSMC2`, :class:`controllers.spid.SPID` and
:class:`controllers.admittance.Admittance` works on a tuple of coefficients, made when the
gains change, and a short list of state floats. :mod:`app.run.fast1dof` and
:mod:`app.run.batch1dof` run the same law in their own loops: they read both here, and write
the state back at the end of a chunk, so that the object goes on where their loop stopped.
The order of each tuple is the class's own (its ``_scalar`` and ``_s``, documented there).
"""

from __future__ import annotations


class ScalarStep:
    """Mixin: :attr:`scalar_coefficients` and :attr:`scalar_state` of a 1-DOF step."""

    __slots__ = ()

    @property
    def scalar_coefficients(self) -> tuple[float, ...]:
        """The coefficients ``step_scalar`` uses (read only: remade by a gain change)."""
        return self._scalar

    @property
    def scalar_state(self) -> list[float]:
        """The state ``step_scalar`` updates, in the class's order (the list itself)."""
        return self._s

    @scalar_state.setter
    def scalar_state(self, value: list[float]) -> None:
        self._s = list(value)
