"""numba kernels of the arm's exact implicit Coulomb friction and the small dense linear
algebra it needs (moved from :mod:`plants.arm_physics`, whose :func:`dynamics_ws` calls
them). :func:`solve_friction` is :func:`plants.arm_friction.solve_friction` ported loop for
loop (tests compare them).
"""

from __future__ import annotations

import math
import time

import numpy as np

from plants.jit import njit

MAX_PIVOTS, MAX_SWEEPS = 8, 500


# ---------------------------------------------------------------------------------------
# small dense linear algebra (n <= a dozen)
# ---------------------------------------------------------------------------------------


@njit(inline="always")  # part of its callers' code only: not cached alone
def cholesky_into(A, L):
    """``A = L Lᵀ`` for SPD ``A`` (n, n), ``L`` lower triangular (its upper part zeroed);
    False if a pivot is not positive (``L`` then partly written)."""
    n = A.shape[0]
    for j in range(n):
        s = A[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if not s > 0.0:
            return False
        d = math.sqrt(s)
        L[j, j] = d
        for i in range(j + 1, n):
            t = A[i, j]
            for k in range(j):
                t -= L[i, k] * L[j, k]
            L[i, j] = t / d
        for i in range(j):
            L[i, j] = 0.0
    return True


@njit(inline="always")  # part of its callers' code only: not cached alone
def cholesky_inverse(A, W):
    """``W = A⁻¹`` for SPD ``A`` (n, n) by Cholesky; returns False if A is not SPD."""
    n = A.shape[0]
    L = np.zeros((n, n))
    if not cholesky_into(A, L):
        return False
    # inverse of L (lower), then W = L⁻ᵀ L⁻¹
    Li = np.zeros((n, n))
    for j in range(n):
        Li[j, j] = 1.0 / L[j, j]
        for i in range(j + 1, n):
            s = 0.0
            for k in range(j, i):
                s -= L[i, k] * Li[k, j]
            Li[i, j] = s / L[i, i]
    for i in range(n):
        for j in range(i + 1):
            s = 0.0
            for k in range(i, n):
                s += Li[k, i] * Li[k, j]
            W[i, j] = s
            W[j, i] = s
    return True


@njit(inline="always")  # part of its callers' code only: not cached alone
def chol_solve_into(L, b, x):
    """``x = (L Lᵀ)⁻¹ b`` for the factor ``L`` of :func:`cholesky_into` (``x`` may not be
    ``b``)."""
    n = L.shape[0]
    for i in range(n):
        s = b[i]
        for k in range(i):
            s -= L[i, k] * x[k]
        x[i] = s / L[i, i]
    solve_upper_into(L.T, x, x)


@njit(inline="always")  # part of its callers' code only: not cached alone
def solve_upper_into(U, b, x):
    """``x = U⁻¹ b`` for an upper triangular ``U`` (n, n), by back substitution (``x`` may be
    ``b``)."""
    n = U.shape[0]
    for i in range(n - 1, -1, -1):
        s = b[i]
        for k in range(i + 1, n):
            s -= U[i, k] * x[k]
        x[i] = s / U[i, i]


@njit(cache=True)
def solve_small(A, b, x):
    """``x = A⁻¹ b``: Cholesky, or Gaussian elimination with pivoting if A is not SPD."""
    n = A.shape[0]
    L = np.zeros((n, n))
    if cholesky_into(A, L):
        chol_solve_into(L, b, x)
        return
    G = A.copy()
    r = b.copy()
    for j in range(n):
        p = j
        for i in range(j + 1, n):
            if abs(G[i, j]) > abs(G[p, j]):
                p = i
        if p != j:
            for k in range(n):
                G[j, k], G[p, k] = G[p, k], G[j, k]
            r[j], r[p] = r[p], r[j]
        for i in range(j + 1, n):
            m = G[i, j] / G[j, j]
            for k in range(j, n):
                G[i, k] -= m * G[j, k]
            r[i] -= m * r[j]
    solve_upper_into(G, r, x)


# ---------------------------------------------------------------------------------------
# exact implicit Coulomb friction (plants.arm.solve_friction, ported)
# ---------------------------------------------------------------------------------------


@njit(cache=True)
def _polish(W, A, u, c, stuck, sign, has_wu, wu, v, lam):
    """One active-set guess: solve for λ_S, set v; return (ok, flip_stuck, flip_slide)."""
    n = u.shape[0]
    n_stuck = 0
    for i in range(n):
        lam[i] = c[i] * sign[i]
        if stuck[i]:
            n_stuck += 1
    if n_stuck == 0:
        for i in range(n):
            s = u[i]
            for j in range(n):
                s -= W[i, j] * lam[j]
            v[i] = s
    elif n_stuck == n:
        for i in range(n):
            if has_wu:
                lam[i] = wu[i]
            else:  # W⁻¹ u = A u
                s = 0.0
                for j in range(n):
                    s += A[i, j] * u[j]
                lam[i] = s
            v[i] = 0.0
    else:
        r = np.empty(n)
        for i in range(n):
            s = u[i]
            for j in range(n):
                s -= W[i, j] * lam[j]
            r[i] = s
        S = np.empty(n_stuck, np.int64)
        k = 0
        for i in range(n):
            if stuck[i]:
                S[k] = i
                k += 1
        if n_stuck == 1:
            i = S[0]
            lam_i = r[i] / W[i, i]
            for j in range(n):
                v[j] = r[j] - W[j, i] * lam_i
            lam[i] = lam_i
        else:
            WS = np.empty((n_stuck, n_stuck))
            rS = np.empty(n_stuck)
            for a in range(n_stuck):
                rS[a] = r[S[a]]
                for b in range(n_stuck):
                    WS[a, b] = W[S[a], S[b]]
            lS = np.empty(n_stuck)
            solve_small(WS, rS, lS)
            for j in range(n):
                s = r[j]
                for a in range(n_stuck):
                    s -= W[j, S[a]] * lS[a]
                v[j] = s
            for a in range(n_stuck):
                lam[S[a]] = lS[a]
        for a in range(n_stuck):
            v[S[a]] = 0.0
    flip_stuck = np.zeros(n, np.bool_)
    flip_slide = np.zeros(n, np.bool_)
    ok = True
    for i in range(n):
        if not (sign[i] * v[i] > 0.0 or stuck[i]):
            flip_stuck[i] = True
            ok = False
        if not abs(lam[i]) <= c[i]:
            flip_slide[i] = True
            ok = False
    return ok, flip_stuck, flip_slide


@njit(cache=True)
def solve_friction(W, A, u, c, stuck0, sign0, has_wu, wu, v, lam):
    """:func:`plants.arm.solve_friction` (block principal pivoting, then projected
    Gauss-Seidel polished the same way) writing ``v`` and ``λ``; ``A = W⁻¹``."""
    n = u.shape[0]
    if has_wu:
        rest = True
        for i in range(n):
            if not abs(wu[i]) <= c[i]:
                rest = False
        if rest:
            for i in range(n):
                v[i] = 0.0
                lam[i] = wu[i]
            return
    stuck = stuck0.copy()
    sign = sign0.copy()
    any_stuck = False
    all_sign = True
    for i in range(n):
        any_stuck = any_stuck or stuck[i]
        all_sign = all_sign and sign[i] != 0.0
    if not any_stuck and not all_sign:
        for i in range(n):
            if sign[i] == 0.0:
                sign[i] = np.sign(u[i])
            stuck[i] = sign[i] == 0.0
    for _ in range(MAX_PIVOTS):
        ok, flip_stuck, flip_slide = _polish(W, A, u, c, stuck, sign, has_wu, wu, v, lam)
        if ok:
            return
        for i in range(n):
            stuck[i] = (stuck[i] and not flip_slide[i]) or flip_stuck[i]
            if stuck[i]:
                sign[i] = 0.0
            elif flip_slide[i]:
                sign[i] = np.sign(lam[i])
    # projected Gauss-Seidel on λ, then polish its active set
    pl = np.zeros(n)
    pv = u.copy()
    v2 = np.empty(n)
    l2 = np.empty(n)
    for sweep in range(MAX_SWEEPS):
        for i in range(n):
            new = min(max(pl[i] + pv[i] / W[i, i], -c[i]), c[i])
            d = new - pl[i]
            if d != 0.0:
                for j in range(n):
                    pv[j] -= W[j, i] * d
                pl[i] = new
        if sweep % 5 == 4:
            for i in range(n):
                stuck[i] = abs(pl[i]) < c[i] * (1.0 - 1e-12)
                sign[i] = 0.0 if stuck[i] else np.sign(pl[i])
            ok, _, _ = _polish(W, A, u, c, stuck, sign, has_wu, wu, v2, l2)
            if ok:
                for i in range(n):
                    v[i] = v2[i]
                    lam[i] = l2[i]
                return
    for i in range(n):
        v[i] = pv[i]
        lam[i] = pl[i]


@njit(inline="always")  # part of its callers' code only: not cached alone
def warm_kernels(W, u, c, sign, v, lam):
    """Last step's active set (``sign == 0``: stuck) if it still holds; else False."""
    n = u.shape[0]
    n_stuck = 0
    for i in range(n):
        if sign[i] == 0.0:
            n_stuck += 1
    if n_stuck == n:
        return False
    stuck = np.empty(n, np.bool_)
    for i in range(n):
        stuck[i] = sign[i] == 0.0
    ok, _, _ = _polish(W, W, u, c, stuck, sign, False, u, v, lam)
    return ok



#: Rough CPU seconds to compile these kernels on a cold cache (app/run/warm.py's progress).
WARM_UP_COLD_S = 4.0


def warm_up() -> float:
    """Compile (or load from numba's cache) the kernels alone, on a small problem; seconds
    taken (plants.arm_physics's warm-up compiles them again as parts of its kernels)."""
    t0 = time.perf_counter()
    n = 2
    W, A, e = np.eye(n), np.eye(n), np.ones(n)
    solve_small(A, e, np.empty(n))
    solve_friction(W, A, e, np.full(n, 0.1), np.zeros(n, np.bool_), np.ones(n), False,
                   np.zeros(n), np.empty(n), np.empty(n))
    return time.perf_counter() - t0
