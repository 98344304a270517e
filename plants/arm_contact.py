"""The arm's contacts: the interaction buffer ``EP`` from its environment, hand and ground,
and where the ground touches the arm (moved from :mod:`plants.arm`).

:class:`ArmContact` is a part of :class:`plants.arm.Arm` (a mixin: it holds no state of its
own and works on the arm's attributes).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from . import arm_buffers as ab


class ArmContact:
    """The environment, hand and ground contacts of :class:`plants.arm.Arm`."""

    def ground_contacts(self) -> list[tuple[str, np.ndarray, float]]:
        """Where the floor touches the arm now: ``(name, point, normal force [N])`` for the
        tool point and every ground joint pressed into it (empty when off or free)."""
        out = []
        g = self.ground
        if g is None:
            return out
        pin.forwardKinematics(self.model, self.data, self.q, self.v)
        pin.computeJointJacobians(self.model, self.data, self.q)
        for name, x, xdot, margin in self._ground_points():
            n = -float(g.force(x - [0.0, 0.0, margin], xdot)[2])
            if n > 0.0:
                out.append((name, x.copy(), n))
        return out

    def _ground_points(self):
        """``(name, x, ẋ, margin)`` of the tool point and the ground joints' origins (needs
        ``forwardKinematics`` and ``computeJointJacobians`` at the current state)."""
        pts = [(self.tool_frame, np.array(self.x, float), np.array(self.xdot, float), 0.0)]
        for j in self.ground_joints:
            Jj = pin.getJointJacobian(self.model, self.data, j,
                                      pin.LOCAL_WORLD_ALIGNED).reshape(6, -1)[:3]
            pts.append((self.model.names[j], np.array(self.data.oMi[j].translation),
                        Jj @ self.v, self.params.ground_margin))
        return pts

    def _ground_body_torque(self) -> np.ndarray:
        """``Σ J_cᵀ f_c`` of the ground on the ground joints' origins [N·m], (nv,) (the
        numpy reference of :func:`plants.arm_physics.ground_into`)."""
        tq = np.zeros(self.nv)
        g = self.ground
        if g is None:
            return tq
        m, d = self.model, self.data
        pin.forwardKinematics(m, d, self.q, self.v)
        pin.computeJointJacobians(m, d, self.q)
        margin = np.array([0.0, 0.0, self.params.ground_margin])
        for j in self.ground_joints:
            Jj = pin.getJointJacobian(m, d, j, pin.LOCAL_WORLD_ALIGNED).reshape(6, -1)[:3]
            f = g.force(d.oMi[j].translation - margin, Jj @ self.v)
            if f[2] != 0.0:
                tq += Jj.T @ f
        return tq

    def interaction_params(self) -> np.ndarray:
        """``EP`` of :mod:`plants.arm_physics` from the environment and hand (cached by
        identity)."""
        env, hp = self.environment, self.hand.params
        if self.buffers.ep_key[0] is env and self.buffers.ep_key[1] is hp:
            return self.buffers.EP
        EP = np.zeros(32)
        cls = type(env).__name__
        if env is None or cls == "NoContact":
            pass
        elif cls == "PlaneWall" and env.law in ("linear", "rubber"):
            EP[ab.EP_KIND], EP[ab.EP_LAW] = ab.ENV_WALL, env.law == "rubber"
            EP[ab.EP_STIFFNESS], EP[ab.EP_DAMPING] = env.stiffness, env.damping
            EP[ab.EP_WALL_POINT : ab.EP_WALL_POINT + 3] = env.point
            EP[ab.EP_WALL_NORMAL : ab.EP_WALL_NORMAL + 3] = env.normal
        elif cls == "Pole" and env.law in ("linear", "rubber"):
            EP[ab.EP_KIND], EP[ab.EP_LAW] = ab.ENV_POLE, env.law == "rubber"
            EP[ab.EP_STIFFNESS], EP[ab.EP_DAMPING] = env.stiffness, env.damping
            EP[ab.EP_POLE_CENTER : ab.EP_POLE_CENTER + 2] = env.center
            EP[ab.EP_POLE_REACH] = env.radius + env.tool_radius
            EP[ab.EP_POLE_Z_MIN], EP[ab.EP_POLE_Z_MAX] = env.z_min, env.z_max
        else:
            EP[ab.EP_KIND] = ab.ENV_GIVEN  # other environments: force(x, v) called in Python
        EP[ab.EP_HAND_STIFFNESS : ab.EP_HAND_MAX_FORCE + 1] = hp.stiffness, hp.damping, hp.max_force
        g = self.ground
        if g is not None:
            pr = self.params
            EP[ab.EP_GROUND_ON], EP[ab.EP_GROUND_HEIGHT] = 1.0, g.point[2]
            EP[ab.EP_GROUND_STIFFNESS], EP[ab.EP_GROUND_DAMPING] = g.stiffness, g.damping
            EP[ab.EP_GROUND_FIRST_ROW] = 2.0  # the chain's rows from the third joint on
            EP[ab.EP_GROUND_LINK_HEIGHT] = g.point[2] + pr.ground_margin
        self.buffers.EP, self.buffers.ep_key = EP, (env, hp)
        return EP
