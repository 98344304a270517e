"""Bumpless retune: what ``[controller] retune = "bumpless"`` does at a live gain change.

The paper's law (36) keeps its proxy history ``a(k-1..k-3)`` across a gain change, so the
PID part of (27b) is re-evaluated with the new K, B, L on the old history: unsaturated, τ
jumps by about ``ΔK·∇a/T + ΔL·a`` (:class:`controllers.psmc2.PSMC2`). That is the default
(``retune = "paper"``) and is left unchanged.

With ``retune = "bumpless"``, at the first step k after a change of gains:

1. ``τ*_old(k)`` is (36a)-(36c) with the **old** coefficients on the state as it is;
2. the target is ``τ*_old(k)``, except where the new bound is larger (``F' > F``), where it
   is ``τ_old(k) = F sat(τ*_old/F)``, so that ``τ(k) = F' sat(target/F')`` equals what the
   old gains would have output, within what the new bound allows;
3. ``τ*_new(k)`` is (36a)-(36c) with the **new** coefficients on the same state, and the
   whole proxy history is shifted by one constant,

   .. math:: a(k-i) \\leftarrow a(k-i) + \\delta, \\quad i = 1, 2, 3, \\qquad
             \\delta = (\\mathrm{target} - \\tau^*_{new}) / (C_1 - C_2 + C_3),

   where ``C1 - C2 + C3 = L T (H + T) / (J + H T + T²)`` (new gains) is how much τ* moves
   per unit of a constant shift: only the integral part ``L a`` changes (``∇a`` and
   ``∇²a``, the proxy's displacement and velocity, are kept), which is the classic bumpless
   transfer of a PID: the integrator absorbs the difference;
4. the step then runs (36) with the new coefficients, so ``τ*(k) = target`` to rounding.

SPID (7) is treated the same way on its integral ``I(k-1) ← I(k-1) + δ``, with
``δ = (target − τ*_new) / L``. On a joint with ``L = 0`` (no integral state) there is nothing
to absorb the difference and the change acts as in the paper's mode. Later steps are the
paper's law with the new gains. The C reference (``controllers/c/psmc2.h``) does exactly
these operations in this order.
"""

from __future__ import annotations

import numpy as np


def target(tau_star_old, F_old, F_new):
    """Step 2: the τ* the new gains must give at the switch (arrays broadcast)."""
    clipped = np.minimum(np.maximum(tau_star_old, -F_old), F_old)
    return np.where(F_new > F_old, clipped, tau_star_old)


def target_scalar(tau_star_old: float, F_old: float, F_new: float) -> float:
    """:func:`target` for plain floats."""
    if F_new > F_old:
        return F_old if tau_star_old > F_old else (-F_old if tau_star_old < -F_old
                                                    else tau_star_old)
    return tau_star_old


def shift(goal, tau_star_new, per_unit, L):
    """Step 3: the shift δ (0 where ``L = 0``, the slope is not positive, or δ overflows)."""
    ok = (np.asarray(L) > 0.0) & (per_unit > 0.0)
    delta = np.where(ok, (goal - tau_star_new) / np.where(ok, per_unit, 1.0), 0.0)
    return np.where(np.isfinite(delta), delta, 0.0)


def shift_scalar(goal: float, tau_star_new: float, per_unit: float, L: float) -> float:
    """:func:`shift` for plain floats."""
    if not (L > 0.0 and per_unit > 0.0):
        return 0.0
    delta = (goal - tau_star_new) / per_unit
    return delta if abs(delta) <= 1.7976931348623157e308 else 0.0
