"""Exact implicit Coulomb friction coupled through the inverse inertia (the numpy reference
path of the arm, :mod:`plants.arm`; the compiled one is in :mod:`plants.arm_physics`).
Moved from :mod:`plants.arm`.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg.lapack import dposv as _dposv


def solve_friction(
    W: np.ndarray,
    u: np.ndarray,
    c: np.ndarray,
    stuck_hint: np.ndarray | None = None,
    sign_hint: np.ndarray | None = None,
    Wu_inv: np.ndarray | None = None,
    A=None,
    max_pivots: int = 8,
    max_sweeps: int = 500,
) -> tuple[np.ndarray, np.ndarray]:
    """Exact implicit Coulomb friction coupled through the inverse inertia ``W``.

    Find the friction impulse ``λ`` and velocity ``v = u − W λ`` with ``|λ_i| ≤ c_i`` and
    ``λ_i = c_i sgn(v_i)`` whenever ``v_i ≠ 0`` (the maximal-dissipation / box-LCP
    conditions; ``W`` symmetric positive definite makes the solution unique). ``u`` is the
    velocity the joints would have without Coulomb friction.

    Method (exact for the active set): guess which joints stick (``S``, ``v_S = 0``) and the
    signs of the sliding ones (``R``, ``λ_R = c_R s_R``); then ``λ_S`` solves the small
    linear system ``W_SS λ_S = u_S − W_SR λ_R`` (Cholesky). The guess is accepted only if every KKT
    condition holds (``|λ_S| ≤ c_S``, ``s_R v_R ≥ 0``); otherwise the violating joints are
    flipped (block principal pivoting). If that does not settle within ``max_pivots``,
    projected Gauss-Seidel sweeps on ``λ`` (convergent for SPD ``W``) produce a new guess,
    which is polished the same way. Stuck joints get exactly ``v_i = 0``.

    Args:
        W: inverse of the (damped) inertia of the moving joints, (n, n).
        u: friction-free velocity, (n,).
        c: impulse bounds ``h F_c`` (≥ 0), (n,).
        stuck_hint, sign_hint: warm start (e.g. the previous step's ``v == 0`` and signs).
        Wu_inv: ``W⁻¹ u`` if known (it is ``h τ`` when the arm starts at rest); used to
            test "everything sticks" without a solve.
        A: unused (kept for callers of the first version).

    Returns:
        ``(v, lam)``.
    """
    n = u.shape[0]
    if Wu_inv is not None and (np.abs(Wu_inv) <= c).all():
        return np.zeros(n), Wu_inv.copy()
    if stuck_hint is None:
        stuck = np.zeros(n, bool)
        sign = np.sign(u)
    else:
        stuck = stuck_hint
        sign = sign_hint
        if not stuck.any() and not sign.all():
            sign = np.where(sign == 0, np.sign(u), sign)
            stuck = sign == 0
    cache = [A]
    for _ in range(max_pivots):
        ok, v, lam, flip_stuck, flip_slide = _polish(W, u, c, stuck, sign, Wu_inv, cache)
        if ok:
            return v, lam
        stuck = (stuck & ~flip_slide) | flip_stuck
        sign = np.where(stuck, 0.0, np.where(flip_slide, np.sign(lam), sign))
    # Projected Gauss-Seidel on λ (dual coordinate descent), then polish its active set.
    lam = np.zeros(n)
    v = u.copy()
    diag = np.diag(W).copy()
    for sweep in range(max_sweeps):
        for i in range(n):
            new = min(max(lam[i] + v[i] / diag[i], -c[i]), c[i])
            d = new - lam[i]
            if d != 0.0:
                v -= W[:, i] * d
                lam[i] = new
        if sweep % 5 == 4:
            stuck = np.abs(lam) < c * (1.0 - 1e-12)
            sign = np.where(stuck, 0.0, np.sign(lam))
            ok, v2, lam2, _, _ = _polish(W, u, c, stuck, sign, Wu_inv, cache)
            if ok:
                return v2, lam2
    return v, lam


def _polish(W, u, c, stuck, sign, Wu_inv, cache):
    """Solve the linear system of one active-set guess and check its KKT conditions.

    With ``λ_R = c_R s_R`` and ``r = u − W_{:,R} λ_R``, the stuck joints need
    ``W_SS λ_S = r_S`` (Cholesky, LAPACK ``dposv``); then ``v = r − W_{:,S} λ_S``.
    """
    n = u.shape[0]
    lam = c * sign
    n_stuck = int(np.count_nonzero(stuck))
    if n_stuck == 0:
        v = u - W @ lam
    elif n_stuck == n:
        lam = Wu_inv.copy() if Wu_inv is not None else np.linalg.solve(W, u)
        v = np.zeros(n)
    else:
        S = np.flatnonzero(stuck)
        r = u - W @ lam
        if n_stuck == 1:
            i = S[0]
            lam_i = r[i] / W[i, i]
            v = r - W[:, i] * lam_i
            lam[i] = lam_i
        else:
            _, lam_S, info = _dposv(W[S][:, S], r[S])
            if info != 0:  # not positive definite numerically: fall back to LU
                lam_S = np.linalg.solve(W[S][:, S], r[S])
            v = r - W[:, S] @ lam_S
            lam[S] = lam_S
        v[S] = 0.0
    slide_ok = (sign * v > 0.0) | stuck
    hold_ok = np.abs(lam) <= c  # sliding joints have |λ| = c exactly
    if slide_ok.all() and hold_ok.all():
        return True, v, lam, None, None
    return False, v, lam, ~slide_ok, ~hold_ok  # flips: slide -> stick, stick -> slide
