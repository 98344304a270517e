"""numba kernels of SO(3): the exponential and logarithm maps and the rotation error, as
controllers.cartesian's exp3 / log3 (moved from :mod:`app.run.task_kernel`, whose IK and
virtual object call them; tests compare both).
"""

from __future__ import annotations

import math
import time

import numpy as np

from plants.jit import njit

_SMALL = 1e-6  # as controllers.cartesian


# ---------------------------------------------------------------------------------------
# SO(3), as controllers.cartesian.exp3 / log3
# ---------------------------------------------------------------------------------------


@njit(cache=True)
def exp3_into(wx, wy, wz, R):
    """``R = exp([w]×)`` (Rodrigues; Taylor below 1e-6 rad)."""
    th2 = wx * wx + wy * wy + wz * wz
    th = math.sqrt(th2)
    if th < _SMALL:
        a, b = 1.0 - th2 / 6.0, 0.5 - th2 / 24.0
    else:
        a, b = math.sin(th) / th, (1.0 - math.cos(th)) / th2
    R[0, 0] = 1.0 - b * (wy * wy + wz * wz)
    R[1, 1] = 1.0 - b * (wx * wx + wz * wz)
    R[2, 2] = 1.0 - b * (wx * wx + wy * wy)
    R[0, 1] = -a * wz + b * wx * wy
    R[1, 0] = a * wz + b * wx * wy
    R[0, 2] = a * wy + b * wx * wz
    R[2, 0] = -a * wy + b * wx * wz
    R[1, 2] = -a * wx + b * wy * wz
    R[2, 1] = a * wx + b * wy * wz


@njit(cache=True)
def log3_into(R, w):
    """``w = log3(R)``, ``‖w‖ ≤ π`` (the axis from the symmetric part near π)."""
    sx = 0.5 * (R[2, 1] - R[1, 2])
    sy = 0.5 * (R[0, 2] - R[2, 0])
    sz = 0.5 * (R[1, 0] - R[0, 1])
    c = 0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1.0)
    c = min(1.0, max(-1.0, c))
    sin_th = math.sqrt(sx * sx + sy * sy + sz * sz)
    th = math.atan2(sin_th, c)
    if th < _SMALL:
        k = 1.0 + th * th / 6.0
    elif c > -0.5:
        k = th / sin_th
    else:
        d = np.empty(3)
        for i in range(3):
            d[i] = max((R[i, i] - c) / (1.0 - c), 0.0)
        i = 0
        if d[1] > d[i]:
            i = 1
        if d[2] > d[i]:
            i = 2
        a = np.empty(3)
        a[i] = math.sqrt(d[i])
        for j in range(3):
            if j != i:
                a[j] = 0.5 * (R[i, j] + R[j, i]) / ((1.0 - c) * a[i])
        if a[0] * sx + a[1] * sy + a[2] * sz < 0.0:
            for j in range(3):
                a[j] = -a[j]
        na = math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])
        for j in range(3):
            w[j] = th / na * a[j]
        return
    w[0], w[1], w[2] = k * sx, k * sy, k * sz


@njit(cache=True)
def _rot_error(Rt, R, w):
    """``w = log3(Rt Rᵀ)``."""
    E = np.empty((3, 3))
    for a in range(3):
        for b in range(3):
            E[a, b] = Rt[a, 0] * R[b, 0] + Rt[a, 1] * R[b, 1] + Rt[a, 2] * R[b, 2]
    log3_into(E, w)



#: Rough CPU seconds to compile these kernels on a cold cache (app/run/warm.py's progress).
WARM_UP_COLD_S = 3.0


def warm_up() -> float:
    """Compile (or load from numba's cache) the kernels with the types the task kernel and
    the tests pass them; seconds taken."""
    t0 = time.perf_counter()
    R, w = np.eye(3), np.zeros(3)
    exp3_into(0.1, 0.2, 0.3, R)
    log3_into(R, w)
    _rot_error(np.eye(3), R, w)
    return time.perf_counter() - t0
