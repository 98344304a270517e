"""The arm's numpy reference path: observation, one (sub)step with the friction solve, the
soft limits (moved from :mod:`plants.arm`, whose docstring states the laws).

:class:`ArmReferencePath` is a part of :class:`plants.arm.Arm` (a mixin: it holds no state
of its own and works on the arm's attributes); ``Arm(..., backend="numpy")`` steps with it,
and the numba path is checked against it.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
from scipy.linalg.lapack import dposv as _dposv

from .arm_friction import solve_friction


class ArmReferencePath:
    """The numpy reference path of :class:`plants.arm.Arm`."""

    def _observe_numpy(self, sample: bool) -> None:
        """:meth:`observe` in numpy (the reference path)."""
        m, d, fid = self.model, self.data, self.tool_frame_id
        # (6, nv) also for one joint (pinocchio returns a (6, 1) matrix as a vector)
        J6 = pin.computeFrameJacobian(m, d, self.q, fid, pin.LOCAL_WORLD_ALIGNED).reshape(6, -1)
        self.buffers.J6 = J6
        J = J6[:3]
        OB = np.zeros((6, 3))
        JF = np.zeros((2, self.nv))
        OB[0] = x = self._oMf_tool.translation
        OB[1] = xdot = J @ self.v
        if self.hand_target is not None:
            # Same law as SpringHand.force_on_robot, in plain floats (3 components).
            hp = self.hand.params
            k, dmp = hp.stiffness, hp.damping
            tx, ty, tz = (float(c) for c in np.asarray(self.hand_target, float).reshape(3))
            px, py, pz = x.tolist()
            vx, vy, vz = xdot.tolist()
            hx = k * (tx - px) - dmp * vx
            hy = k * (ty - py) - dmp * vy
            hz = k * (tz - pz) - dmp * vz
            norm = math.sqrt(hx * hx + hy * hy + hz * hz)
            if norm > hp.max_force:
                sc = hp.max_force / norm
                hx, hy, hz = hx * sc, hy * sc, hz * sc
            OB[2] = (-hx, -hy, -hz)
        if self.environment is not None:
            OB[3] = self.environment.force(x, xdot)
        body = None
        if self.ground is not None:  # the floor: at the tool point (sensed) and the joints
            OB[3] = OB[3] + self.ground.force(x, xdot)
            body = self._ground_body_torque()
        OB[4] = OB[2] + OB[3]
        JF[0] = J.T @ OB[4]
        if body is not None:
            JF[0] += body
        if sample:
            if self.sensor_read is not None:
                OB[5] = self.sensor_read(OB[4].copy())
                JF[1, : self.dof] = (J.T @ OB[5])[self.active]
                if body is not None:
                    JF[1, : self.dof] += body[self.active]
            else:
                OB[5] = OB[4]
                JF[1, : self.dof] = JF[0, self.active]
        else:
            OB[5], JF[1] = self.buffers.O[5], self.buffers.JF[1]
        self.buffers.O, self.buffers.JF = OB, JF

    def _substep(self, tau: np.ndarray) -> None:
        h, q, v, dyn, dd = self._h, self.q, self.v, self.dyn_model, self.dyn_data
        tau_net = tau - pin.nonLinearEffects(dyn, dd, q, v)
        if self.payload_model is not None:
            tau_net -= self.payload_gravity(q)
        tau_net -= self.buffers.JF[0]  # force on the robot is −f
        if self._check_limits:
            dist = np.abs(q - self._mid)
            if (dist > self._half).any():
                tau_net += self._limit_torque(q, v)
        if self._all_active:
            W = pin.computeMinverse(dyn, dd, q)
            u = v + W @ (h * tau_net - self._hD * v)
            if self._frictionless:
                v_new = u
            else:
                v_new = self._warm_friction(W, u)
                if v_new is None:
                    stuck = v == 0.0
                    v_new, self.lam = solve_friction(
                        W, u, self._c, stuck, np.sign(v),
                        h * tau_net if stuck.all() else None)
                    self._remember_active_set(v_new)  # (a warm success keeps the set)
            v_full = v_new
        else:
            a = self.active
            A = pin.crba(dyn, dd, q)[np.ix_(a, a)]
            W = np.linalg.inv(A)
            va = v[a]
            ta = tau_net[a]
            stuck = va == 0.0
            u = va + W @ (h * ta - self._hD[a] * va)
            v_new, self.lam = solve_friction(
                W, u, self._c, stuck, np.sign(va), h * ta if stuck.all() else None, A)
            v_full = np.zeros(self.nv)
            v_full[a] = v_new
        X = self.buffers.X.copy()
        X[1] = v_full
        X[0] = q + h * v_full
        self.buffers.X, self.buffers.status = X, None

    def _remember_active_set(self, v_new: np.ndarray) -> None:
        """Keep the stuck/sliding pattern of this step as the next step's first guess."""
        stuck = v_new == 0.0
        self._sign = np.sign(v_new)
        self.buffers.X[3, : self.dof] = self._sign  # the numba path's copy of the same memory
        self._stuck_mask = stuck
        self._stuck_idx = np.flatnonzero(stuck)
        self._n_stuck = int(self._stuck_idx.size)

    def _warm_friction(self, W: np.ndarray, u: np.ndarray):
        """:func:`_polish` for last step's active set, inlined (the usual case); None if the
        set changed, then :func:`solve_friction` pivots from it."""
        n_stuck = self._n_stuck
        if n_stuck == self.dof:
            return None
        sign = self._sign
        c = self._c
        lam = c * sign
        r = u - W @ lam
        if n_stuck == 0:
            v_new = r
        elif n_stuck == 1:
            i = int(self._stuck_idx[0])
            lam_i = r[i] / W[i, i]
            if abs(lam_i) > c[i]:
                return None
            v_new = r - W[:, i] * lam_i
            v_new[i] = 0.0
            lam[i] = lam_i
        else:
            S = self._stuck_idx
            _, lam_S, info = _dposv(W[S][:, S], r[S])
            if info != 0 or (np.abs(lam_S) > c[S]).any():
                return None
            v_new = r - W[:, S] @ lam_S
            v_new[S] = 0.0
            lam[S] = lam_S
        if not ((sign * v_new > 0.0) | self._stuck_mask).all():
            return None
        self.lam = lam
        return v_new

    def _limit_torque(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Soft joint limits: spring-damper pushing back beyond the URDF limits [N·m]."""
        over = np.maximum(q - self.upper, 0.0)
        under = np.maximum(self.lower - q, 0.0)
        outside = (over > 0) | (under > 0)
        k, d = self.params.limit_stiffness, self.params.limit_damping
        return -k * over + k * under - d * v * outside
