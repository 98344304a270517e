"""The arm's contacts: the interaction buffer ``EP`` from its environment, hand and ground,
and where the ground touches the arm (moved from :mod:`plants.arm`).

:class:`ArmContact` is a part of :class:`plants.arm.Arm` (a mixin: it holds no state of its
own and works on the arm's attributes).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from .arm_buffers import (
    ENV_GIVEN,
    ENV_POLE,
    ENV_WALL,
    EP_DAMPING,
    EP_GROUND_DAMPING,
    EP_GROUND_FIRST_ROW,
    EP_GROUND_HEIGHT,
    EP_GROUND_LINK_HEIGHT,
    EP_GROUND_ON,
    EP_GROUND_STIFFNESS,
    EP_HAND_MAX_FORCE,
    EP_HAND_STIFFNESS,
    EP_KIND,
    EP_LAW,
    EP_POLE_CENTER,
    EP_POLE_REACH,
    EP_POLE_Z_MAX,
    EP_POLE_Z_MIN,
    EP_STIFFNESS,
    EP_WALL_NORMAL,
    EP_WALL_POINT,
)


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
            EP[EP_KIND], EP[EP_LAW] = ENV_WALL, env.law == "rubber"
            EP[EP_STIFFNESS], EP[EP_DAMPING] = env.stiffness, env.damping
            EP[EP_WALL_POINT : EP_WALL_POINT + 3] = env.point
            EP[EP_WALL_NORMAL : EP_WALL_NORMAL + 3] = env.normal
        elif cls == "Pole" and env.law in ("linear", "rubber"):
            EP[EP_KIND], EP[EP_LAW] = ENV_POLE, env.law == "rubber"
            EP[EP_STIFFNESS], EP[EP_DAMPING] = env.stiffness, env.damping
            EP[EP_POLE_CENTER : EP_POLE_CENTER + 2] = env.center
            EP[EP_POLE_REACH] = env.radius + env.tool_radius
            EP[EP_POLE_Z_MIN], EP[EP_POLE_Z_MAX] = env.z_min, env.z_max
        else:
            EP[EP_KIND] = ENV_GIVEN  # any other environment: its force(x, v) is called from Python
        EP[EP_HAND_STIFFNESS : EP_HAND_MAX_FORCE + 1] = hp.stiffness, hp.damping, hp.max_force
        g = self.ground
        if g is not None:
            pr = self.params
            EP[EP_GROUND_ON], EP[EP_GROUND_HEIGHT] = 1.0, g.point[2]
            EP[EP_GROUND_STIFFNESS], EP[EP_GROUND_DAMPING] = g.stiffness, g.damping
            EP[EP_GROUND_FIRST_ROW] = 2.0  # the chain's rows from the third joint on
            EP[EP_GROUND_LINK_HEIGHT] = g.point[2] + pr.ground_margin
        self.buffers.EP, self.buffers.ep_key = EP, (env, hp)
        return EP
