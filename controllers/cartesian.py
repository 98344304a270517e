"""A Cartesian virtual object for the tool pose: (6)/(40) in translation and on SO(3).

The paper's conclusion leaves open "to define the virtual object dynamics in the task
space". This is (6) for a pose ``(x_d, R_d)`` with diagonal (3×3) mass and damping:

.. math::

    m_t \\dot v_d = -b_t v_d - f + f_d                         \\quad \\text{(6), translation}
    m_r \\dot\\omega_d = -b_r \\omega_d - n + n_d               \\quad \\text{(6), rotation}
    \\dot x_d = v_d, \\qquad \\dot R_d = [\\omega_d]_\\times R_d

and its backward Euler, (40) on each axis (with docs/errata.md's correction of (40a)):

.. math::

    v_d(k) = (m_t v_d(k-1) - T (f(k) - f_d(k))) / (m_t + b_t T)        \\quad (40a)
    x_d(k) = x_d(k-1) + T v_d(k)                                        \\quad (40b)
    \\omega_d(k) = (m_r \\omega_d(k-1) - T (n(k) - n_d(k))) / (m_r + b_r T)
    R_d(k) = \\exp(T \\omega_d(k)) R_d(k-1)

``f`` and ``n`` are the force and the torque from the robot to the environment and the
hand (docs/errata.md's sign), about the tool point, in world axes. ``ω_d`` is in world axes too
(pinocchio's ``LOCAL_WORLD_ALIGNED``), and so are the diagonals of ``m_r`` and ``b_r``:
with equal diagonal entries (the defaults) that is the same as a body-fixed sphere, whose
gyroscopic term ``ω × m_r ω`` is zero. The rotation update is exact on SO(3): a rotation
about one fixed axis turns by ``T ω`` per sample, so its angle follows (40) exactly.

If the sensor gives a force only, the hand acts at one point ``r`` away from the tool
point, so the torque about the tool point is ``n = r × f`` (:func:`torque_about_tool`);
a hand holding the tool point itself (``r = 0``) applies no torque, and the virtual
object then keeps its orientation.

``exp3`` and ``log3`` are written here in numpy (``controllers`` imports only numpy); the
tests check them against pinocchio's.
"""

from __future__ import annotations

import math

import numpy as np

from .gains import GainError, check_dt, check_value

#: Below this angle [rad] exp3/log3 use their Taylor series (the closed forms lose digits).
_SMALL = 1e-6


def hat(w) -> np.ndarray:
    """The skew matrix ``[w]×`` of a 3-vector (``[w]× u = w × u``)."""
    wx, wy, wz = (float(c) for c in w)
    return np.array([[0.0, -wz, wy], [wz, 0.0, -wx], [-wy, wx, 0.0]])


def exp3(w) -> np.ndarray:
    """Rotation matrix ``exp([w]×)`` of a rotation vector ``w`` [rad] (Rodrigues)."""
    w = np.asarray(w, dtype=float).reshape(3)
    th2 = float(w @ w)
    th = math.sqrt(th2)
    if th < _SMALL:
        a, b = 1.0 - th2 / 6.0, 0.5 - th2 / 24.0
    else:
        a, b = math.sin(th) / th, (1.0 - math.cos(th)) / th2
    K = hat(w)
    return np.eye(3) + a * K + b * (K @ K)


def log3(R) -> np.ndarray:
    """Rotation vector ``w`` with ``exp3(w) = R`` and ``‖w‖ ≤ π`` (inverse of :func:`exp3`).

    Near π the axis comes from the symmetric part ``(R + Rᵀ)/2 = cos θ I + (1 − cos θ) a aᵀ``,
    where the skew part ``sin θ [a]×`` has lost its digits.
    """
    R = np.asarray(R, dtype=float)
    if R.shape != (3, 3) or not np.all(np.isfinite(R)):
        raise ValueError(f"log3 needs a finite 3x3 rotation matrix, got shape {R.shape}")
    s = 0.5 * np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])  # sin θ a
    c = min(1.0, max(-1.0, 0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1.0)))  # cos θ
    sin_th = math.sqrt(float(s @ s))
    th = math.atan2(sin_th, c)
    if th < _SMALL:
        return s * (1.0 + th * th / 6.0)  # θ / sin θ
    if c > -0.5:  # θ < 2π/3: the skew part is well conditioned
        return s * (th / sin_th)
    # θ near π: a_i² = (R_ii − cos θ) / (1 − cos θ); signs from the largest component
    d = np.clip((np.diag(R) - c) / (1.0 - c), 0.0, None)
    i = int(np.argmax(d))
    a = np.empty(3)
    a[i] = math.sqrt(d[i])
    for j in range(3):
        if j != i:
            a[j] = 0.5 * (R[i, j] + R[j, i]) / ((1.0 - c) * a[i])
    if a @ s < 0.0:  # the skew part keeps the sign of sin θ a (θ < π)
        a = -a
    return (th / math.sqrt(float(a @ a))) * a


def torque_about_tool(f, r) -> np.ndarray:
    """``n = r × f``: torque about the tool point of a force ``f`` acting at offset ``r`` [m]."""
    return np.cross(np.asarray(r, dtype=float).reshape(3), np.asarray(f, dtype=float).reshape(3))


def _diagonal(name: str, value, strict: bool) -> np.ndarray:
    arr = check_value(name, value, strict=strict)
    arr = np.asarray(arr, dtype=float)
    if arr.ndim == 0:
        return np.full(3, float(arr))
    if arr.shape != (3,):
        raise GainError(f"{name} must be one number or 3 (a diagonal), got shape {arr.shape}")
    return arr.copy()


class CartesianAdmittance:
    """Virtual object of the tool pose: mass ``m_t`` [kg] and damping ``b_t`` [N·s/m],
    rotational inertia ``m_r`` [kg·m²] and damping ``b_r`` [N·m·s/rad], each one number or
    a 3-vector (the diagonal).

    State: ``x_d`` (3,) [m], ``R_d`` (3, 3), ``v_d`` (3,) [m/s], ``w_d`` (3,) [rad/s], all in
    world axes. ``step`` returns ``(x_d, R_d)``.
    """

    def __init__(self, m_t=1.0, b_t=1.0, m_r=0.01, b_r=0.01, dt: float = 1e-3) -> None:
        self.dt = check_dt(dt)
        self.set_params(m_t, b_t, m_r, b_r)
        self.reset(np.zeros(3))

    def set_params(self, m_t, b_t, m_r, b_r) -> None:
        """Change the four diagonals live (m > 0, b ≥ 0); the velocity state is kept."""
        m_t, b_t = _diagonal("m_t", m_t, True), _diagonal("b_t", b_t, False)
        m_r, b_r = _diagonal("m_r", m_r, True), _diagonal("b_r", b_r, False)
        self.m_t, self.b_t, self.m_r, self.b_r = m_t, b_t, m_r, b_r
        T = self.dt
        m = np.concatenate([m_t, m_r])
        den = m + np.concatenate([b_t, b_r]) * T
        self._ca, self._cb = m / den, T / den  # (40a) per axis: v = c_a v − c_b (f − f_d)

    @property
    def params(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(m_t, b_t, m_r, b_r)``, each a (3,) diagonal."""
        return self.m_t, self.b_t, self.m_r, self.b_r

    @property
    def coefficients(self) -> tuple[np.ndarray, np.ndarray]:
        """``(c_a, c_b)`` of (40a), (6,) each: translation axes, then rotation axes."""
        return self._ca.copy(), self._cb.copy()

    @property
    def coefficient_arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """:attr:`coefficients` without the copies, for a compiled lane that packs them: the
        arrays are replaced, never edited, by :meth:`set_params`, so a kept reference tells
        whether they changed. Do not write into them."""
        return self._ca, self._cb

    def reset(self, x0, R0=None, v0=0.0, w0=0.0) -> None:
        """Start at pose ``(x0, R0)`` (default orientation: identity), at rest by default."""
        x0 = np.array(x0, dtype=float).reshape(-1)
        R0 = np.eye(3) if R0 is None else np.array(R0, dtype=float)
        if x0.shape != (3,) or R0.shape != (3, 3):
            raise ValueError(f"pose must be x0 (3,) and R0 (3, 3), got {x0.shape}, {R0.shape}")
        if not (np.all(np.isfinite(x0)) and np.all(np.isfinite(R0))):
            raise ValueError("x0 and R0 must be finite")
        if np.max(np.abs(R0.T @ R0 - np.eye(3))) > 1e-6 or np.linalg.det(R0) < 0:
            raise ValueError("R0 must be a rotation matrix (orthonormal, det +1)")
        self.x_d, self.R_d = x0, R0
        self.v_d = np.broadcast_to(np.asarray(v0, dtype=float), (3,)).copy()
        self.w_d = np.broadcast_to(np.asarray(w0, dtype=float), (3,)).copy()

    def hold(self, x, R, v=0.0, w=0.0) -> None:
        """Put the object at pose ``(x, R)`` with velocity ``(v, w)`` (no dynamics).

        The task-space lane calls this when the arm cannot reach the pose: the object is
        held at the best reachable one and keeps only the velocity the arm achieved, so it
        neither drifts beyond the workspace nor winds up.
        """
        self.x_d = np.array(x, dtype=float).reshape(3)
        self.R_d = np.array(R, dtype=float).reshape(3, 3)
        self.v_d = np.broadcast_to(np.asarray(v, dtype=float), (3,)).copy()
        self.w_d = np.broadcast_to(np.asarray(w, dtype=float), (3,)).copy()

    def step(self, f, f_d=0.0, n=0.0, n_d=0.0) -> tuple[np.ndarray, np.ndarray]:
        """(40) per axis: advance one sample with force ``f(k)`` [N] and torque ``n(k)``
        [N·m] (robot -> environment and hand, about the tool point, world axes) and their
        desired values; return ``(x_d(k), R_d(k))``."""
        ca, cb, T = self._ca, self._cb, self.dt
        u_t = np.asarray(f, dtype=float) - f_d
        u_r = np.asarray(n, dtype=float) - n_d
        self.v_d = ca[:3] * self.v_d - cb[:3] * u_t  # (40a)
        self.w_d = ca[3:] * self.w_d - cb[3:] * u_r
        self.x_d = self.x_d + T * self.v_d  # (40b)
        self.R_d = exp3(T * self.w_d) @ self.R_d  # (40b) on SO(3), world-frame increment
        return self.x_d, self.R_d


__all__ = ["CartesianAdmittance", "exp3", "hat", "log3", "torque_about_tool"]
