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
* :func:`psmc2_command` and :func:`psmc2_proxy` - (36a)-(36d) and (36e), the two halves of
  :func:`psmc2_step`, for a caller whose applied force is not (36d)'s own (the
  transpose-Jacobian lanes, :mod:`app.run.task_jt`).

The 1-DOF batch (:mod:`app.run.batch1dof`) calls :func:`psmc2_step` and :func:`spid_step`.
The arm's kernels (:mod:`app.run.joint_servo_kernel`, and through it :mod:`app.run.task_kernel`
and the transpose-Jacobian lanes) call :func:`psmc2_command` then :func:`psmc2_proxy` (the two
halves of :func:`psmc2_step`, so that a caller may apply another force than (36d)'s), or
:func:`spid_step`, per joint on the rows of ``CP`` and ``CS`` named in
:mod:`app.run.kernel_buffers`, which hold the controllers' own coefficients and state.

The scalar helpers take the coefficients as the controllers' ``scalar_coefficients`` hold
them, the state as their ``scalar_state`` and ``e = p_d − p``, and return the new values; the
caller keeps (and ages) its state, so the same helper serves one lane (the 1-DOF kernel) and
N lanes (the batch). ``inline="always"``: each is compiled into its caller; a caller's module
declares this file in ``plants.numba_cache.depends_on`` so that a change here makes its cache
stale. No ``fastmath``: the operations run in :mod:`controllers`'s order.
"""

from __future__ import annotations

import time

try:  # always numba where it exists (the 1-DOF batch is compiled even with PSMC_TUNER_NUMBA=0)
    from numba import njit
except ImportError:  # pragma: no cover - only without numba: the arm's numpy path runs
    from plants.jit import njit


@njit(cache=True, inline="always", error_model="numpy")
def saturate(x, F):
    """``F sat(x / F)`` of (36d): ``x`` clipped to ``[−F, F]`` (NaN passes through)."""
    return F if x > F else (-F if x < -F else x)


@njit(cache=True, inline="always", error_model="numpy")
def psmc2_command(Cs, C1, C2, C3, M_T2, H_T, J_T2, F, a1, a2, a3, pd1, pd2, e1, e2, p_d, e):
    """(36a)-(36d) for one sample: ``(τ, σ, τ*, τ_f)``; arguments as :func:`psmc2_step`'s."""
    tau_f = M_T2 * (p_d - 2.0 * pd1 + pd2)  # (36a)
    sigma = e + H_T * (e - e1) + J_T2 * (e - 2.0 * e1 + e2)  # (36b)
    tau_star = tau_f + Cs * sigma + C1 * a1 - C2 * a2 + C3 * a3  # (36c)
    return saturate(tau_star, F), sigma, tau_star, tau_f  # (36d)


@njit(cache=True, inline="always", error_model="numpy")
def psmc2_proxy(E1, B, T2, D, a1, a2, tau, tau_f):
    """(36e): the proxy state ``a(k)`` from the force ``τ`` applied and (36a)'s ``τ_f``."""
    return (E1 * a1 - B * a2 + T2 * (tau - tau_f)) / D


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
    tau, sigma, tau_star, tau_f = psmc2_command(Cs, C1, C2, C3, M_T2, H_T, J_T2, F,
                                                a1, a2, a3, pd1, pd2, e1, e2, p_d, e)
    return tau, psmc2_proxy(E1, B, T2, D, a1, a2, tau, tau_f), sigma, tau_star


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
    psmc2_command(*([1.0] * 17))
    psmc2_proxy(*([1.0] * 8))
    virtual_object_velocity(1.0, 1e-3, 0.0, 1.0, 0.0)
    return time.perf_counter() - t0


__all__ = ["psmc2_command", "psmc2_proxy", "psmc2_step", "saturate", "spid_step",
           "virtual_object", "virtual_object_limited", "virtual_object_velocity", "warm_up"]
