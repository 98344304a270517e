"""PSMC2: Kikuuwe's sliding-mode-like position controller, discrete form (36).

The continuous law is the differential-algebraic equation (26):

.. math::

    \\tau = M\\ddot p_d + B\\ddot a + K\\dot a + L a                    \\quad (26a)
    \\tau = F\\,\\mathrm{sgn}(\\sigma - (\\dot a + H\\ddot a + J\\dddot a))  \\quad (26b)

where :math:`\\sigma = e + H\\dot e + J\\ddot e`, :math:`e = p_d - p`, and :math:`a` is the
proxy state (the proxy sits at :math:`p_s = p + \\dot a`). Its backward-Euler solution is
(36a)-(36e) with the coefficients (31)-(34). With M = J = 0 it is PSMC (Kikuuwe 2010).

Live retune: the paper's law keeps ``a(k-1..k-3)`` across a gain change (τ jumps by about
``ΔK·∇a/T + ΔL·a``). With ``retune = "bumpless"`` the first step after the change
evaluates (36a)-(36c) with the old coefficients, shifts the whole history ``a(k-i) += δ``,
``δ = (τ*_old − τ*_new) / (C1 − C2 + C3)`` (new coefficients; ``τ*_old`` clipped to the old
F where the new F is larger), so that (36c) gives the old τ*, then runs (36) with the new
gains; no shift where L = 0 (:mod:`controllers.retune`, the same in ``c/psmc2.h``).
"""

from __future__ import annotations

import numpy as np

from . import retune as _retune
from .base import Servo
from .gains import GainError, Gains


def psmc2_coefficients(K, B, L, H, J, T):
    """Return ``(Cs, C1, C2, C3, D)`` of (31)-(34) and the (36e) denominator ``D``.

    ``D = B + K T + L T²``; every argument may be an array (they broadcast).
    """
    D = B + K * T + L * T * T
    den = J + H * T + T * T
    Cs = T * D / den  # (31)
    C1 = (K * H - B + L * T * (2 * H + T)) / den + J * (B + 2 * K * T + 3 * L * T * T) / (
        T * T * den
    )  # (32)
    C2 = ((K + L * T) * H - B) / den + J * (2 * B + 3 * K * T + 3 * L * T * T) / (
        T * T * den
    )  # (33)
    C3 = J * D / (T * T * den)  # (34)
    return Cs, C1, C2, C3, D


class PSMC2(Servo):
    """The PSMC2 family, (36). Subclasses only choose which of M and J are forced to 0.

    Proxy state across a live gain change: ``a(k-1..k-3)`` is kept, so the PID part of
    (27b) is re-evaluated with the new K, B, L on the old proxy history. Unsaturated, τ
    therefore jumps by about ``ΔK·∇a/T + ΔL·a`` at the change (``∇a/T`` ≈ the tracking error,
    ``a`` ≈ the integral of the error), then the proxy re-settles on the new sliding surface
    with the new H and J. τ never leaves [-F, F] and no NaN can arise, because the (36e)
    denominator ``B + KT + LT²`` is kept positive by validation. With
    ``retune = "bumpless"`` the next step shifts the proxy history instead, so that τ is
    continuous at the change (:mod:`controllers.retune`).
    """

    _bumpless_old = None

    def _coefficient_set(self) -> dict:
        return {"tau_star": (self._M_T2, self._H_T, self._J_T2, self._Cs, self._C1, self._C2,
                             self._C3),
                "F": self._F, "scalar": self._scalar}

    def _tau_star(self, c, p_d, e):
        """(36a)-(36c) with the coefficients ``c`` on the current state (the step's order)."""
        M_T2, H_T, J_T2, Cs, C1, C2, C3 = c
        tau_f = M_T2 * (p_d - 2.0 * self.pd1 + self.pd2)
        e1 = self.e1
        sigma = e + H_T * (e - e1) + J_T2 * (e - 2.0 * e1 + self.e2)
        return tau_f + Cs * sigma + C1 * self.a1 - C2 * self.a2 + C3 * self.a3

    def _bumpless(self, old: dict, p_d, e) -> None:
        """Shift ``a(k-1..k-3)`` so that this step's τ is the old gains' (controllers.retune)."""
        new = self._coefficient_set()
        goal = _retune.target(self._tau_star(old["tau_star"], p_d, e), old["F"], self._F)
        per_unit = self._C1 - self._C2 + self._C3
        delta = _retune.shift(goal, self._tau_star(new["tau_star"], p_d, e), per_unit,
                              self.effective_gains.L)
        self.a1, self.a2, self.a3 = self.a1 + delta, self.a2 + delta, self.a3 + delta

    def _bumpless_scalar(self, old: dict, p_d: float, e: float) -> None:
        a1, a2, a3, pd1, pd2, e1, e2 = self._s

        def tau_star(c):
            Cs, C1, C2, C3, D, M_T2, H_T, J_T2 = c[:8]
            tau_f = M_T2 * (p_d - 2.0 * pd1 + pd2)
            sigma = e + H_T * (e - e1) + J_T2 * (e - 2.0 * e1 + e2)
            return tau_f + Cs * sigma + C1 * a1 - C2 * a2 + C3 * a3

        new = self._scalar
        goal = _retune.target_scalar(tau_star(old["scalar"]), old["scalar"][10], new[10])
        delta = _retune.shift_scalar(goal, tau_star(new), new[1] - new[2] + new[3],
                                     self._scalar_gain("L"))
        self._s[0:3] = [a1 + delta, a2 + delta, a3 + delta]

    def _update_coefficients(self, gains: Gains) -> None:
        T = self.dt
        K, B, L, H, J = gains.K, gains.B, gains.L, gains.H, gains.J
        coefficients = psmc2_coefficients(K, B, L, H, J, T)
        if np.any(np.asarray(coefficients[-1]) <= 0.0):  # D, the (36e) denominator
            raise GainError("K, B and L must not all be zero (B + K·T + L·T² must be > 0)")
        self._Cs, self._C1, self._C2, self._C3, self._D = coefficients
        self._M_T2 = gains.M / (T * T)
        self._H_T = H / T
        self._J_T2 = J / (T * T)
        self._E1 = 2.0 * B + K * T  # (36e) numerator coefficients
        self._B = B
        self._T2 = T * T  # T² of (36e): the scalar step's T_s (see T2)
        self._F = gains.F
        self._scalar = (
            tuple(
                float(np.asarray(x).reshape(-1)[0])
                for x in (
                    self._Cs,
                    self._C1,
                    self._C2,
                    self._C3,
                    self._D,
                    self._M_T2,
                    self._H_T,
                    self._J_T2,
                    self._E1,
                    self._B,
                    self._F,
                )
            )
            if gains.is_scalar()
            else None
        )

    @property
    def coefficient_arrays(self) -> tuple:
        """The coefficients of :meth:`step`, one value (or array of lanes) each, in the
        order of :attr:`scalar_coefficients`: Cs, C1, C2, C3, D, M/T², H/T, J/T², E1, B, F."""
        return (self._Cs, self._C1, self._C2, self._C3, self._D, self._M_T2, self._H_T,
                self._J_T2, self._E1, self._B, self._F)

    @property
    def T2(self) -> float:
        """T² [s²], the factor of (36e) that the scalar step uses."""
        return self._T2

    def reset(self, p_d0, p0) -> None:
        p_d0, p0 = self._state_shape(p_d0, p0)
        e0 = p_d0 - p0
        z = np.zeros(self._shape)
        self.a1, self.a2, self.a3 = z.copy(), z.copy(), z.copy()
        self.pd1, self.pd2 = p_d0.copy(), p_d0.copy()
        self.e1, self.e2 = e0.copy(), e0.copy()
        # Plain-float mirror for step_scalar (only meaningful for one scalar lane).
        self._s = [
            0.0,
            0.0,
            0.0,
            float(p_d0.flat[0]),
            float(p_d0.flat[0]),
            float(e0.flat[0]),
            float(e0.flat[0]),
        ]
        self._clear_outputs()

    def step(self, p_d, p) -> np.ndarray:
        """(36a)-(36e): return τ(k) for p_d(k), p(k); also sets ``sigma`` and ``tau_star``."""
        p_d, e = self._error(p_d, p)
        tau_f = self._M_T2 * (p_d - 2.0 * self.pd1 + self.pd2)  # (36a)
        e1 = self.e1
        sigma = e + self._H_T * (e - e1) + self._J_T2 * (e - 2.0 * e1 + self.e2)  # (36b)
        tau_star = (
            tau_f + self._Cs * sigma + self._C1 * self.a1 - self._C2 * self.a2 + self._C3 * self.a3
        )  # (36c)
        F = self._F
        tau = np.minimum(np.maximum(tau_star, -F), F)  # (36d): F sat(τ*/F)
        a = (self._E1 * self.a1 - self._B * self.a2 + self._T2 * (tau - tau_f)) / self._D  # (36e)
        self.a3, self.a2, self.a1 = self.a2, self.a1, a
        self.pd2, self.pd1 = self.pd1, p_d
        self.e2, self.e1 = e1, e
        self.sigma, self.tau_star = sigma, tau_star
        return tau

    def step_scalar(self, p_d: float, p: float) -> float:
        """(36) in plain Python floats; same law and state as :meth:`step` for one lane."""
        Cs, C1, C2, C3, D, M_T2, H_T, J_T2, E1, B, F = self._scalar  # type: ignore[misc]
        e = p_d - p
        if self._bumpless_old is not None:
            old, self._bumpless_old = self._bumpless_old, None
            self._bumpless_scalar(old, p_d, e)
        a1, a2, a3, pd1, pd2, e1, e2 = self._s
        tau_f = M_T2 * (p_d - 2.0 * pd1 + pd2)
        sigma = e + H_T * (e - e1) + J_T2 * (e - 2.0 * e1 + e2)
        tau_star = tau_f + Cs * sigma + C1 * a1 - C2 * a2 + C3 * a3
        tau = F if tau_star > F else (-F if tau_star < -F else tau_star)
        a = (E1 * a1 - B * a2 + self._T2 * (tau - tau_f)) / D
        self._s = [a, a1, a2, p_d, pd1, e, e1]
        self.sigma_scalar = sigma
        return tau

    def proxy_state(self) -> np.ndarray:
        """``a(k-1)``, the proxy state; the proxy sits at ``p + ∇a/T``."""
        return self.a1


class PSMC2AFF(PSMC2):
    """PSMC2+AFF: (36) with M and J as set."""


class PSMC2NoAFF(PSMC2):
    """PSMC2: (36) with M = 0."""

    forced_zero = ("M",)


class PSMCAFF(PSMC2):
    """PSMC+AFF: (36) with J = 0."""

    forced_zero = ("J",)


class PSMC(PSMC2):
    """PSMC: (36) with M = J = 0, i.e. Eq. (32) of Kikuuwe et al. 2010."""

    forced_zero = ("M", "J")
