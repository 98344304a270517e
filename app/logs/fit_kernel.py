"""The fit's compiled open-loop replay over windows (numba, cached like the plants' kernels).

One step of the plants' law (``plants/joint1dof.py`` and ``plants/arm.py``), per window,
starting from the log's state at the window's first sample::

    (M_k + A + h D) v⁺ = (M_k + A) v + h u_k − λ,   |λ_i| ≤ h F_c,i  (λ_i = h F_c,i sgn v⁺_i
                                                                        where v⁺_i ≠ 0)
    q⁺ = q + h v⁺

``M_k`` is the link inertia (pinocchio's ``crba``) and ``u_k = τ_k − f_k − n(q_k, v_k)`` the
applied minus nonlinear forces, both evaluated once on the log's own trajectory (so a
window's replay stays a few microseconds per step); ``A`` the armature (on the 1-DOF robot
``M_k = 0`` and ``A = M_r``), ``D`` the viscous and ``F_c`` the Coulomb friction. The friction
problem is the minimum of ``½ v⁺ᵀ S v⁺ − rᵀ v⁺ + Σ h F_c,i |v⁺_i|`` (``S`` the left matrix,
``r`` the right side), solved directly when every joint keeps sliding the way it moves (a
Cholesky solve, checked: the common case), otherwise by coordinate descent (exact in one
sweep for one joint,
otherwise until no velocity changes by more than 1e-13 of the largest, at most ``sweeps``
sweeps, warm-started from ``v``).
"""

from __future__ import annotations

import sys
import time

import numpy as np
from numba import njit

import plants.arm_friction_kernel
from plants import jit as _plants_jit
from plants import numba_cache
from plants.arm_friction_kernel import chol_solve_into, cholesky_into

if not _plants_jit.AVAILABLE:  # PSMC_TUNER_NUMBA=0: the plants' helpers are plain Python, and
    cholesky_into = njit(inline="always")(cholesky_into)  # this kernel is always compiled
    chol_solve_into = njit(inline="always")(chol_solve_into)


@njit(cache=True)
def _sliding_solve(S, r, v, h, Fc, L, x, rhs):
    """The friction problem's solution if every joint keeps sliding the way it moves:
    ``S x = r − h F_c sgn(v)`` (Cholesky, the plants' :func:`cholesky_into` and
    :func:`chol_solve_into`; ``rhs`` a scratch row), accepted when no joint is at rest and every
    ``sgn(x_i) = sgn(v_i)`` (then it is the minimum, exactly); False otherwise."""
    n = S.shape[0]
    for a in range(n):
        if v[a] == 0.0:
            return False
    if not cholesky_into(S, L):
        return False
    for a in range(n):
        rhs[a] = r[a] - h * Fc[a] * (1.0 if v[a] > 0.0 else -1.0)
    chol_solve_into(L, rhs, x)
    for a in range(n):
        if (x[a] > 0.0) != (v[a] > 0.0) or x[a] == 0.0:
            return False
    return True


@njit(cache=True)
def replay_windows(Mlink, u, q_log, v_log, starts, W, A, D, Fc, h, sweeps, out_q, out_v):
    n = A.shape[0]
    S = np.empty((n, n))
    r = np.empty(n)
    L = np.empty((n, n))
    x = np.empty(n)
    rhs = np.empty(n)
    for w in range(starts.shape[0]):
        k0 = starts[w]
        q = q_log[k0].copy()
        v = v_log[k0].copy()
        for j in range(W):
            k = k0 + j
            for a in range(n):
                acc = 0.0
                for b in range(n):
                    m = Mlink[k, a, b]
                    if a == b:
                        m += A[a]
                    S[a, b] = m
                    acc += m * v[b]
                r[a] = acc + h * u[k, a]
                S[a, a] += h * D[a]
            vn = v.copy()
            if n > 1 and _sliding_solve(S, r, v, h, Fc, L, x, rhs):
                for a in range(n):
                    vn[a] = x[a]
                todo = 0
            else:
                todo = sweeps if n > 1 else 1
            for _ in range(todo):
                change = 0.0
                for a in range(n):
                    z = r[a]
                    for b in range(n):
                        if b != a:
                            z -= S[a, b] * vn[b]
                    bound = h * Fc[a]
                    if z > bound:
                        new = (z - bound) / S[a, a]
                    elif z < -bound:
                        new = (z + bound) / S[a, a]
                    else:
                        new = 0.0
                    change = max(change, abs(new - vn[a]))
                    vn[a] = new
                if change <= 1e-13 * (1.0 + np.abs(vn).max()):
                    break
            for a in range(n):
                q[a] += h * vn[a]
                v[a] = vn[a]
                out_q[w, j, a] = q[a]
                out_v[w, j, a] = v[a]


# numba's cache checks only this file; _sliding_solve compiles plants.arm_friction_kernel's
# Cholesky helpers in, so a change there must make its cache stale too (plants/numba_cache.py).
numba_cache.depends_on(numba_cache.kernels_of(sys.modules[__name__]), plants.arm_friction_kernel)


def warm_up() -> float:
    """Compile (or load from numba's cache) the kernels: one joint and two (``psmc-tuner
    warm``). Returns the seconds taken, as every module's ``warm_up`` does."""
    t0 = time.perf_counter()
    for n in (1, 2):
        N, W = 4, 2
        M = np.zeros((N, n, n))
        u = np.ones((N, n))
        q = np.zeros((N, n))
        v = np.full((N, n), 0.1)
        oq = np.empty((1, W, n))
        ov = np.empty((1, W, n))
        replay_windows(M, u, q, v, np.zeros(1, np.int64), W, np.ones(n), np.ones(n),
                       np.ones(n), 1e-3, 5, oq, ov)
    return time.perf_counter() - t0
