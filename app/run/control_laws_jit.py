"""The control laws, compiled: each written once here as an inline numba helper.

:mod:`controllers` is the reference, in numpy and plain Python floats; these are the same
laws for the compiled runners, which call them and so hold no copy of their own
(``tests/test_control_laws_jit.py`` checks both: each helper equals :mod:`controllers` to the
bit, and no other compiled module writes a law out):

* :func:`saturate` - ``F sat(x / F)`` of (36d), also the clip of the saturated PID (7);
* :func:`psmc2_step` - (36a)-(36e), the PSMC2 family (PSMC2+AFF, PSMC2, PSMC+AFF, PSMC: the
  schemes differ only in which of M and J are zero in their coefficients (31)-(34));
* :func:`spid_step` - the saturated PID (7) with its integral (SPID+AFF, SPID);
* :func:`virtual_object_velocity`, :func:`virtual_object` and
  :func:`virtual_object_limited` - the admittance's virtual object (40a)-(40b), the last
  with the optional limits on its own state (:class:`controllers.Admittance`);
* :func:`shift_history` and :func:`servo_outputs` - (36)/(7) in the arm's form: one weighted
  sum of a joint's history per output, with the coefficients laid out in ``CP`` and the
  history in ``CS`` (rows named in :mod:`app.run.kernel_buffers`; built by
  :class:`app.run.joint_control.JointControl`). The sums round differently from (36)'s own
  order (about 1e-12 relative), so this form is pinned to :mod:`controllers` to a tolerance.

The scalar helpers take the coefficients as the controllers' ``scalar_coefficients`` hold
them, the state as their ``scalar_state`` and ``e = p_d − p``, and return the new values; the
caller keeps (and ages) its state, so the same helper serves one lane (the 1-DOF kernel) and
N lanes (the batch). ``inline="always"``: each is compiled into its caller; a caller's module
declares this file in ``plants._numba_cache.depends_on`` so that a change here makes its cache
stale. No ``fastmath``: the operations run in :mod:`controllers`'s order.
"""

from __future__ import annotations

import time

import numpy as np

from app.run import kernel_buffers as kb

try:  # always numba where it exists (the 1-DOF batch is compiled even with PSMC_TUNER_NUMBA=0)
    from numba import njit
except ImportError:  # pragma: no cover - only without numba: the arm's numpy path runs
    from plants.jit import njit


@njit(cache=True, inline="always", error_model="numpy")
def saturate(x, F):
    """``F sat(x / F)`` of (36d): ``x`` clipped to ``[−F, F]`` (NaN passes through)."""
    return F if x > F else (-F if x < -F else x)


@njit(cache=True, inline="always", error_model="numpy")
def psmc2_step(Cs, C1, C2, C3, D, M_T2, H_T, J_T2, E1, B, F, T2,
               a1, a2, a3, pd1, pd2, e1, e2, p_d, e):
    """(36a)-(36e) for one sample: ``(τ, a(k), σ, τ*)``.

    Args:
        Cs, C1, C2, C3, D: (31)-(34) and the (36e) denominator ``B + KT + LT²``;
        M_T2, H_T, J_T2: ``M/T²``, ``H/T``, ``J/T²``; E1, B: (36e)'s ``2B + KT`` and ``B``;
        F: the force bound; T2: ``T²`` (:attr:`controllers.psmc2.PSMC2.T2`);
        a1, a2, a3: ``a(k−1..k−3)``; pd1, pd2: ``p_d(k−1..k−2)``; e1, e2: ``e(k−1..k−2)``;
        p_d, e: ``p_d(k)`` and ``e(k) = p_d(k) − p(k)``.
    """
    tau_f = M_T2 * (p_d - 2.0 * pd1 + pd2)  # (36a)
    sigma = e + H_T * (e - e1) + J_T2 * (e - 2.0 * e1 + e2)  # (36b)
    tau_star = tau_f + Cs * sigma + C1 * a1 - C2 * a2 + C3 * a3  # (36c)
    tau = saturate(tau_star, F)  # (36d)
    a = (E1 * a1 - B * a2 + T2 * (tau - tau_f)) / D  # (36e)
    return tau, a, sigma, tau_star


@njit(cache=True, inline="always", error_model="numpy")
def spid_step(M_T2, B_T, K, L, F, T, pd1, pd2, e1, integral, p_d, e):
    """The saturated PID (7), ``I(k) = I(k−1) + T e(k)``, for one sample: ``(τ, I(k), τ*)``.

    ``M_T2, B_T, K, L, F`` as :attr:`controllers.spid.SPID.scalar_coefficients`; ``T`` the
    sample time; ``integral`` is ``I(k−1)``.
    """
    integral = integral + T * e
    tau_star = M_T2 * (p_d - 2.0 * pd1 + pd2) + B_T * (e - e1) + K * e + L * integral
    return saturate(tau_star, F), integral, tau_star


@njit(cache=True, inline="always", error_model="numpy")
def virtual_object_velocity(c_a, c_b, v_d, f, f_d):
    """(40a): ``v_d(k) = c_a v_d(k−1) − c_b (f(k) − f_d(k))``, ``c_a = m/(m + bT)``,
    ``c_b = T/(m + bT)``."""
    return c_a * v_d - c_b * (f - f_d)


@njit(cache=True, inline="always", error_model="numpy")
def virtual_object(c_a, c_b, T, p_d, v_d, f, f_d):
    """(40a)-(40b), the paper's virtual object: ``(p_d(k), v_d(k))``."""
    v_d = virtual_object_velocity(c_a, c_b, v_d, f, f_d)
    return p_d + T * v_d, v_d


@njit(cache=True, inline="always", error_model="numpy")
def virtual_object_limited(c_a, c_b, T, v_max, p_min, p_max, p_d, v_d, f, f_d):
    """(40) with the limits on the virtual object's own state (not in the paper;
    :class:`controllers.Admittance`): ``|v_d| ≤ v_max``, then at ``p_min`` / ``p_max`` an
    inelastic end stop (the position held, its outward velocity zeroed). ``∓inf`` / ``inf``:
    no limit. Returns ``(p_d(k), v_d(k))``."""
    v_d = saturate(virtual_object_velocity(c_a, c_b, v_d, f, f_d), v_max)
    p_d = p_d + T * v_d
    if p_d >= p_max:
        p_d = p_max
        if v_d > 0.0:
            v_d = 0.0
    elif p_d <= p_min:
        p_d = p_min
        if v_d < 0.0:
            v_d = 0.0
    return p_d, v_d


@njit(cache=True, inline="always", error_model="numpy")
def shift_history(CS, j):
    """Age joint ``j``'s history one sample: ``H[group, lag] <- H[group, lag - 1]``."""
    for g in range(3):
        for lag in range(kb.N_LAGS - 1, 0, -1):
            CS[g * kb.N_LAGS + lag, j] = CS[g * kb.N_LAGS + lag - 1, j]


@njit(cache=True, inline="always", error_model="numpy")
def servo_outputs(CP, CS, j):
    """(36)/(7) for joint ``j`` once its history holds p_d(k) and e(k): the weighted sums,
    τ by (36d) and a(k) by (36e) into ``CS[CS_A, j]``. Returns (τ, τ*, σ)."""
    r0 = 0.0
    r1 = 0.0
    r2 = 0.0
    for i in range(kb.N_HIST):
        x = CS[i, j]
        r0 += CP[kb.CP_TAU_STAR + i, j] * x
        r1 += CP[kb.CP_SIGMA + i, j] * x
        r2 += CP[kb.CP_A + i, j] * x
    tau = min(max(r0, CP[kb.CP_NEG_F, j]), CP[kb.CP_F, j])  # (36d)
    CS[kb.CS_A, j] = CP[kb.CP_GAMMA, j] * tau + r2  # (36e)
    return tau, r0, r1


#: Rough CPU seconds to compile these helpers alone on a cold cache (app/run/warm.py).
WARM_UP_COLD_S = 2.0


def warm_up() -> float:
    """Compile (or load from numba's cache) the helpers alone, on floats; seconds taken."""
    t0 = time.perf_counter()
    saturate(2.0, 1.0)
    psmc2_step(*([1.0] * 21))
    spid_step(*([1.0] * 12))
    virtual_object(1.0, 1.0, 1e-3, 0.0, 0.0, 1.0, 0.0)
    virtual_object_limited(1.0, 1.0, 1e-3, 1.0, -1.0, 1.0, 0.0, 0.0, 1.0, 0.0)
    CS = np.zeros((kb.N_CS, 1))
    shift_history(CS, 0)
    servo_outputs(np.zeros((kb.N_CP, 1)), CS, 0)
    return time.perf_counter() - t0


__all__ = ["psmc2_step", "saturate", "servo_outputs", "shift_history", "spid_step",
           "virtual_object", "virtual_object_limited", "virtual_object_velocity", "warm_up"]
