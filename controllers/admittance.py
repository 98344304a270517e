"""The admittance virtual object (6), discretised by backward Euler (corrected (40)).

.. math::

    m\\ddot p_d = -b\\dot p_d - f + f_d                              \\quad (6)
    v_d(k) = (m v_d(k-1) - T(f(k) - f_d(k))) / (m + bT)            \\quad (40a)
    p_d(k) = p_d(k-1) + T v_d(k)                                   \\quad (40b)

(ERRATA: the printed (40a) swaps m and b.) ``f`` is the force from the robot to the
environment and the hand, so pushing the environment (f < 0) drives p_d positive.
"""

from __future__ import annotations

import numpy as np

from .gains import GainError, check_dt, check_value


class Admittance:
    """Virtual object of mass ``m`` [kg] and damping ``b`` [N·s/m], per DOF or per lane."""

    def __init__(self, m=1.0, b=1.0, dt: float = 1e-3, dof: int = 1) -> None:
        if int(dof) != dof or dof < 1:
            raise GainError(f"dof must be a positive integer, got {dof!r}")
        self.dt = check_dt(dt)
        self.dof = int(dof)
        self._shape: tuple[int, ...] | None = None
        self.set_params(m, b)

    def set_params(self, m, b) -> None:
        """Change m and b live (validated: m > 0, b >= 0); the velocity state is kept."""
        m = check_value("m", m, strict=True)
        b = check_value("b", b)
        if self._shape is not None:
            for name, v in (("m", m), ("b", b)):
                try:
                    fits = np.broadcast_shapes(np.shape(v), self._shape) == self._shape
                except ValueError:
                    fits = False
                if not fits:
                    raise GainError(
                        f"{name} with shape {np.shape(v)} does not fit state {self._shape}"
                    )
        self.m, self.b = m, b
        T = self.dt
        den = m + b * T
        self._ca = m / den
        self._cb = T / den
        self._scalar = (float(np.ravel(self._ca)[0]), float(np.ravel(self._cb)[0]))

    def reset(self, p_d0, v_d0=0.0) -> None:
        """Start at ``p_d0`` with velocity ``v_d0`` (at rest by default)."""
        p = np.array(p_d0, dtype=float, ndmin=1)
        if p.ndim > 2 or p.shape[-1] != self.dof:
            raise ValueError(
                f"state must have shape ({self.dof},) or (batch, {self.dof}), got {p.shape}"
            )
        self._shape = p.shape
        self.set_params(self.m, self.b)
        self.p_d = p.copy()
        self.v_d = np.broadcast_to(np.asarray(v_d0, dtype=float), p.shape).copy()
        self._s = [float(self.p_d.flat[0]), float(self.v_d.flat[0])]

    def step(self, f, f_d=0.0) -> np.ndarray:
        """(40a)-(40b): advance one sample with measured ``f(k)`` and desired ``f_d(k)``."""
        self.v_d = self._ca * self.v_d - self._cb * (np.asarray(f, dtype=float) - f_d)
        self.p_d = self.p_d + self.dt * self.v_d
        return self.p_d

    def step_scalar(self, f: float, f_d: float = 0.0) -> float:
        """(40) in plain Python floats for one scalar lane."""
        ca, cb = self._scalar
        p_d, v_d = self._s
        v_d = ca * v_d - cb * (f - f_d)
        p_d += self.dt * v_d
        self._s = [p_d, v_d]
        return p_d

    @property
    def state_scalar(self) -> tuple[float, float]:
        """``(p_d, v_d)`` of the scalar lane."""
        return self._s[0], self._s[1]
