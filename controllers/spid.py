"""Saturated PID (7), clipped to [-F, F], without anti-windup (Sec. V-A, docs/errata.md).

Discrete form matching (36): ``I(k) = I(k-1) + T e(k)`` and

.. math:: \\tau = \\mathrm{clip}(M\\nabla^2 p_d/T^2 + B\\nabla e/T + K e + L I, -F, F)
"""

from __future__ import annotations

import numpy as np

from . import retune as _retune
from .base import Servo
from .gains import Gains


class SPID(Servo):
    """SPID+AFF: saturated PID with acceleration feedforward. H and J are unused.

    With ``retune = "bumpless"`` a gain change shifts the integral ``I(k-1)`` at the next
    step so that τ is continuous there (:mod:`controllers.retune`).
    """

    _bumpless_old = None

    def _coefficient_set(self) -> dict:
        return {"c": (self._M_T2, self._B_T, self._K, self._L), "F": self._F,
                "scalar": self._scalar}

    def _tau_star(self, c, p_d, e, integral_prev):
        M_T2, B_T, K, L = c
        integral = integral_prev + self.dt * e
        return M_T2 * (p_d - 2.0 * self.pd1 + self.pd2) + B_T * (e - self.e1) + K * e + L * integral

    def _bumpless(self, old: dict, p_d, e) -> None:
        new = self._coefficient_set()
        goal = _retune.target(self._tau_star(old["c"], p_d, e, self.integral), old["F"], self._F)
        delta = _retune.shift(goal, self._tau_star(new["c"], p_d, e, self.integral),
                              np.asarray(self._L, dtype=float), self._L)
        self.integral = self.integral + delta

    def _bumpless_scalar(self, old: dict, p_d: float, e: float) -> None:
        pd1, pd2, e1, integral = self._s

        def tau_star(c):
            M_T2, B_T, K, L, _ = c
            i = integral + self.dt * e
            return M_T2 * (p_d - 2.0 * pd1 + pd2) + B_T * (e - e1) + K * e + L * i

        new = self._scalar
        goal = _retune.target_scalar(tau_star(old["scalar"]), old["scalar"][4], new[4])
        self._s[3] = integral + _retune.shift_scalar(goal, tau_star(new), new[3], new[3])

    def _update_coefficients(self, gains: Gains) -> None:
        T = self.dt
        self._M_T2 = gains.M / (T * T)
        self._B_T = gains.B / T
        self._K = gains.K
        self._L = gains.L
        self._F = gains.F
        self._scalar = (
            tuple(
                float(np.asarray(x).reshape(-1)[0])
                for x in (self._M_T2, self._B_T, self._K, self._L, self._F)
            )
            if gains.is_scalar()
            else None
        )

    @property
    def coefficient_arrays(self) -> tuple:
        """The coefficients of :meth:`step`, one value (or array of lanes) each, in the
        order of :attr:`scalar_coefficients`: M/T², B/T, K, L, F."""
        return (self._M_T2, self._B_T, self._K, self._L, self._F)

    def reset(self, p_d0, p0) -> None:
        p_d0, p0 = self._state_shape(p_d0, p0)
        e0 = p_d0 - p0
        self.pd1, self.pd2 = p_d0.copy(), p_d0.copy()
        self.e1 = e0.copy()
        self.integral = np.zeros(self._shape)
        self._s = [float(p_d0.flat[0]), float(p_d0.flat[0]), float(e0.flat[0]), 0.0]
        self._clear_outputs()

    def step(self, p_d, p) -> np.ndarray:
        """(7) clipped; ``sigma`` is reported as the error e for plotting."""
        p_d, e = self._error(p_d, p)
        integral = self.integral + self.dt * e
        tau_star = (
            self._M_T2 * (p_d - 2.0 * self.pd1 + self.pd2)
            + self._B_T * (e - self.e1)
            + self._K * e
            + self._L * integral
        )
        F = self._F
        tau = np.minimum(np.maximum(tau_star, -F), F)
        self.pd2, self.pd1, self.e1, self.integral = self.pd1, p_d, e, integral
        self.sigma, self.tau_star = e, tau_star
        return tau

    def step_scalar(self, p_d: float, p: float) -> float:
        """(7) clipped, in plain Python floats."""
        M_T2, B_T, K, L, F = self._scalar  # type: ignore[misc]
        e = p_d - p
        if self._bumpless_old is not None:
            old, self._bumpless_old = self._bumpless_old, None
            self._bumpless_scalar(old, p_d, e)
        pd1, pd2, e1, integral = self._s
        integral += self.dt * e
        tau_star = M_T2 * (p_d - 2.0 * pd1 + pd2) + B_T * (e - e1) + K * e + L * integral
        tau = F if tau_star > F else (-F if tau_star < -F else tau_star)
        self._s = [p_d, pd1, e, integral]
        self.sigma_scalar = e
        return tau


class SPIDNoAFF(SPID):
    """SPID: saturated PID with M = 0."""

    forced_zero = ("M",)
