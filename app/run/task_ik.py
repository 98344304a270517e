"""Differential inverse kinematics for the task-space virtual object: damped least squares.

At every sample the virtual object's pose ``(x_d, R_d)`` is mapped to joint targets ``q_d``
by one damped-least-squares step from the previous ``q_d`` (closed-loop IK: the error is
measured against ``FK(q_d(k−1))``, so a step's residual is corrected by the next one and
never accumulates):

.. math::

    e = [x_d − x(q); \\log_3(R_d R(q)^T)],  \\qquad J = J(q) \\text{ (6 × n, world axes)}
    Δq = J^T (J J^T + λ^2 I)^{-1} e = Σ_i σ_i / (σ_i^2 + λ^2) (u_i^T e) v_i
    λ^2 = λ_{max}^2 (1 − (σ_{min}/ε)^2) \\text{ if } σ_{min} < ε, \\text{ else } 0

The damping is zero away from singularities (exact tracking) and grows smoothly to
``λ_max`` as the smallest singular value ``σ_min`` of ``J`` falls below ``ε`` (Maciejewski
and Klein's singular-region damping; Chiaverini's estimate). The step is bounded by
``‖e‖ / (2 λ_max)`` there, so the arm passes near a singularity (the UR5 wrist at
``q_5 → 0``) without a jump in ``q_d``.

The error acted on per step is clamped (``‖e_t‖ ≤`` 1 cm, ``‖e_r‖ ≤`` 0.05 rad by default,
direction kept): far above any error met while tracking at 1 kHz, it keeps the steps
toward an unreachable target small, so they settle at the workspace boundary instead of
chattering across its singularity.

Limits, in this order:

* joint position limits: a joint whose step would leave ``[lower, upper]`` is put on the
  limit and dropped, and the others solve the rest of ``e`` (at most ``n`` rounds);
* joint velocity limits: if any ``|Δq_i| > v_max,i T`` the whole step is scaled down
  (its direction kept), so every step is feasible.

Both pose errors use world axes, the frame of pinocchio's ``LOCAL_WORLD_ALIGNED``
Jacobian: linear rows are the tool point's velocity, angular rows the tool's angular
velocity, both in world coordinates. The 6-vector mixes metres and radians unweighted.

:class:`DifferentialIK` is the numpy + pinocchio reference; :mod:`app.run.task_kernel` is
the compiled copy that the task-space lanes run (tests hold them equal).
"""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

import numpy as np
import pinocchio as pin

from controllers import exp3, log3
from controllers.errors import PsmcError


class IKParamError(PsmcError, ValueError):
    """An IK parameter is out of its allowed range (the message names the field)."""


@dataclasses.dataclass(frozen=True)
class IKParams:
    """Parameters of the damped-least-squares step.

    Attributes:
        damping: ``λ_max``, the damping at a singularity [m] (mixed units, as ``J``).
        singular_threshold: ``ε``, the smallest singular value below which damping starts.
        velocity_scale: fraction of the model's joint velocity limits allowed per step.
        hold_translation: residual [m] beyond which the pose counts as unreachable.
        hold_rotation: residual [rad] beyond which the pose counts as unreachable.
        max_translation: largest translation error [m] one step acts on (larger errors
            are scaled down, direction kept).
        max_rotation: largest rotation error [rad] one step acts on (likewise).
    """

    damping: float = 0.2
    singular_threshold: float = 0.15
    velocity_scale: float = 1.0
    hold_translation: float = 1e-3
    hold_rotation: float = 1e-2
    max_translation: float = 0.01
    max_rotation: float = 0.05

    def __post_init__(self) -> None:
        for name in ("damping", "singular_threshold", "velocity_scale", "hold_translation",
                     "hold_rotation", "max_translation", "max_rotation"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise IKParamError(f"{name} must be a finite number, got {v!r}")
            if name == "damping" and v < 0:
                raise IKParamError(f"damping = {v!r} is out of range; allowed range [0, inf)")
            if name != "damping" and v <= 0:
                raise IKParamError(f"{name} = {v!r} is out of range; allowed range (0, inf)")


class IKStep(NamedTuple):
    """One IK step: the new ``q_d``, its tool pose, and what limited it."""

    q: np.ndarray
    x: np.ndarray
    R: np.ndarray
    residual: np.ndarray  # (6,) pose error left at q (translation, rotation)
    reachable: bool  # residual within the hold tolerances
    velocity_scaled: bool  # the step was scaled down to the velocity limits
    at_limit: np.ndarray  # (n,) bool: joints put on a position limit
    damping: float  # λ used


def pose_error(x_t, R_t, x, R) -> np.ndarray:
    """``[x_t − x; log3(R_t Rᵀ)]``: the world-axes twist that moves ``(x, R)`` to the target."""
    e = np.empty(6)
    e[:3] = np.asarray(x_t) - x
    e[3:] = log3(np.asarray(R_t) @ np.asarray(R).T)
    return e


def hold_pose(x_t, R_t, x, R, tol_translation: float, tol_rotation: float):
    """Where a held object goes: the pose nearest the target ``(x_t, R_t)`` within the hold
    tolerances of the reached ``(x, R)`` (each part of :func:`pose_error` shortened to its
    tolerance, direction kept; ``R_h = exp3(e_r) R``).

    Not the reached pose itself: the damped step near a singularity lags the target by
    about the tolerance, and snapping that lag to zero let it build up again, a hold
    every few samples, each a kink in ``q_d`` (the acceleration feedforward's ``M/T²``
    made it ``±F`` on every joint). Shortened to the tolerance, the lead stays continuous.
    """
    e = pose_error(x_t, R_t, x, R)
    n_t, n_r = float(np.linalg.norm(e[:3])), float(np.linalg.norm(e[3:]))
    x_h = np.array(x_t, dtype=float).reshape(3)  # a part within its tolerance: unchanged
    R_h = np.array(R_t, dtype=float).reshape(3, 3)
    if n_t > tol_translation:
        x_h = np.asarray(x, dtype=float) + e[:3] * (tol_translation / n_t)
    if n_r > tol_rotation:
        R_h = exp3(e[3:] * (tol_rotation / n_r)) @ np.asarray(R, dtype=float)
    return x_h, R_h


def clamp_error(e: np.ndarray, max_translation: float, max_rotation: float) -> np.ndarray:
    """``e`` scaled down (direction kept) so that ``‖e_t‖ ≤ max_translation`` and
    ``‖e_r‖ ≤ max_rotation``: a far target (out of reach) then gets the small, convergent
    steps of a near one instead of a large step that overshoots across a singularity."""
    nt, nr = float(np.linalg.norm(e[:3])), float(np.linalg.norm(e[3:]))
    s = min(1.0, max_translation / nt if nt > 0 else 1.0, max_rotation / nr if nr > 0 else 1.0)
    return e * s if s < 1.0 else e


def dls_damping(sigma_min: float, damping: float, threshold: float) -> float:
    """``λ²`` of the module docstring for the smallest singular value ``sigma_min``."""
    if sigma_min >= threshold:
        return 0.0
    r = sigma_min / threshold
    return damping * damping * (1.0 - r * r)


def dls_solve(J: np.ndarray, e: np.ndarray, damping: float, threshold: float):
    """``Δq = Σ σ_i/(σ_i² + λ²) (u_iᵀ e) v_i`` by SVD; returns ``(Δq, λ)``.

    ``σ_min`` is the sixth singular value of ``J`` (6, n): 0 when fewer than 6 columns
    (joints) are free, since the pose then has a direction no joint can move.
    """
    U, s, Vt = np.linalg.svd(J, full_matrices=False)
    lam2 = dls_damping(float(s[5]) if s.size >= 6 else 0.0, damping, threshold)
    with np.errstate(divide="ignore", invalid="ignore"):
        g = np.where(s > 0.0, s / (s * s + lam2), 0.0)
    return Vt.T @ (g * (U.T @ e)), math.sqrt(lam2)


class DifferentialIK:
    """Damped least squares on pinocchio's frame Jacobian (numpy reference implementation).

    Args:
        model: pinocchio model of the arm (all joints move).
        frame_id: the tool frame.
        dt: sample time T [s].
        params: :class:`IKParams`.
        lower, upper, velocity_limit: joint limits (default: the model's).
    """

    def __init__(self, model, frame_id: int, dt: float, params: IKParams | None = None,
                 lower=None, upper=None, velocity_limit=None) -> None:
        self.model, self.frame_id, self.dt = model, int(frame_id), float(dt)
        self.data = model.createData()
        self.params = params or IKParams()
        self.lower = np.array(model.lowerPositionLimit if lower is None else lower, float)
        self.upper = np.array(model.upperPositionLimit if upper is None else upper, float)
        vel = np.array(model.velocityLimit if velocity_limit is None else velocity_limit, float)
        if vel.shape != (model.nv,) or not np.all(vel > 0):
            raise IKParamError(f"velocity_limit must be {model.nv} positive numbers [rad/s]")
        self.velocity_limit = vel

    def pose(self, q) -> tuple[np.ndarray, np.ndarray]:
        """Tool pose ``(x, R)`` at ``q`` (world frame)."""
        pin.framesForwardKinematics(self.model, self.data, q)
        M = self.data.oMf[self.frame_id]
        return M.translation.copy(), M.rotation.copy()

    def jacobian(self, q) -> np.ndarray:
        """``J(q)`` (6, n), LOCAL_WORLD_ALIGNED (updates the frame placement too)."""
        return pin.computeFrameJacobian(self.model, self.data, q, self.frame_id,
                                        pin.LOCAL_WORLD_ALIGNED).reshape(6, -1)  # also n = 1

    def step(self, q, x_t, R_t) -> IKStep:
        """One damped-least-squares step from ``q`` toward the pose ``(x_t, R_t)``."""
        p = self.params
        q = np.asarray(q, dtype=float)
        J = self.jacobian(q)
        M = self.data.oMf[self.frame_id]
        e = clamp_error(pose_error(x_t, R_t, M.translation, M.rotation), p.max_translation,
                        p.max_rotation)
        n = q.shape[0]
        free = np.ones(n, bool)
        dq = np.zeros(n)
        lam = 0.0
        lo = np.minimum(self.lower - q, 0.0)  # a joint already beyond a limit may stay there
        hi = np.maximum(self.upper - q, 0.0)
        for _ in range(n):
            rest = e - J[:, ~free] @ dq[~free]
            sol, lam = dls_solve(J[:, free], rest, p.damping, p.singular_threshold)
            dq[free] = sol
            over = free & ((dq < lo) | (dq > hi))
            if not over.any():
                break
            dq[over] = np.clip(dq[over], lo[over], hi[over])  # onto the limit, then dropped
            free &= ~over
            if not free.any():
                break
        at_limit = ~free
        vmax = self.velocity_limit * p.velocity_scale * self.dt
        scale = float(np.max(np.abs(dq) / vmax))
        scaled = scale > 1.0
        if scaled:
            dq = dq / scale
        q_new = q + dq
        x, R = self.pose(q_new)
        res = pose_error(x_t, R_t, x, R)
        ok = (np.linalg.norm(res[:3]) <= p.hold_translation
              and np.linalg.norm(res[3:]) <= p.hold_rotation)
        return IKStep(q_new, x, R, res, bool(ok), scaled, at_limit, lam)


__all__ = ["DifferentialIK", "IKParamError", "IKParams", "IKStep", "clamp_error", "dls_damping",
           "dls_solve", "hold_pose", "pose_error"]
