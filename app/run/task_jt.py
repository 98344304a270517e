"""The transpose-Jacobian form (the paper's other suggestion): servos on the Cartesian error.

The paper's conclusion: "define the virtual object dynamics in the task space and ...
perform the position control in a transpose Jacobian-based method". Here:

1. the virtual object :class:`controllers.CartesianAdmittance` steps (40) per axis, as in
   :mod:`app.run.task_space`;
2. six servos (36)/(7), one per Cartesian axis (x, y, z, and the three rotation axes in
   world coordinates), act on the pose error ``e = [x_d − x; log3(R_d Rᵀ)]`` of the real
   tool; their unsaturated output is a wrench ``w`` (each axis with its own bound ``F`` of
   the task-space gains, normally left unbinding);
3. the joint torque is ``τ = J(q)ᵀ w`` (``LOCAL_WORLD_ALIGNED``), and the bound is enforced
   per joint by scaling the whole vector, ``τ ← s τ`` with ``s = min(1, min_i F_i/|τ_i|)``:
   the direction of ``τ``, and so of the applied wrench ``s w``, is kept;
4. the extension to (36) that this needs: each axis' proxy state is updated (36e) with the
   force actually applied on that axis, ``s w_i``, instead of its own (36d). That is what
   (36e) does when the axis saturates by itself, so with ``s = 1`` the servos are (36)
   exactly, and with ``s < 1`` every axis behaves as if its bound were ``s |τ*_i|``
   (tested against :mod:`controllers` with that bound). SPID's integral ignores ``τ``, as
   in (7).

For the rotation axes the servo's ``p_d`` is the object's rotation integrated in world axes
(``Σ T ω_d``), so the acceleration feed-forward ``M ∇²p_d / T²`` is ``M (ω_d(k) −
ω_d(k−1)) / T``, and ``p = p_d − e``. No IK, no joint targets: ``p_d`` of the trace is the
object's 6 coordinates, ``p`` the tool's, ``τ`` the joint torques.

This form is numpy + pinocchio around two compiled calls for the servos (one lane step ≈ 100 µs;
the IK form is compiled whole).
"""

from __future__ import annotations

import warnings

import numpy as np
import pinocchio as pin

from app.run.arm_lanes import DT, ArmLane, JointControl
from app.run.joint_servo_kernel import servo_command_into, servo_commit_into
from app.run.loop import StepSample
from controllers import LABELS, Admittance, CartesianAdmittance, Gains, log3, make_controller
from plants.arm import Arm, ArmParams
from plants.hand import HandParams, SpringHand

#: Task-space servo gains: Table I's ratios K/M, B/M, L/M (joints 1-3 for translation, the
#: wrist's for rotation) on the UR5's Cartesian inertia at q0, ``diag((J M⁻¹ Jᵀ)⁻¹)`` =
#: (95, 25, 27) kg and (1.2, 2.6, 0.8) kg·m²; H and J as Table I; F unbinding (1e6), so
#: only the joints' bound acts.
_LAMBDA = np.array([95.0, 25.0, 27.0, 1.2, 2.6, 0.8])
_RATIO_K = np.array([3750.0] * 3 + [6000.0] * 3)
_RATIO_B = np.array([25.0] * 3 + [40.0] * 3)
_RATIO_L = np.array([1250.0] * 3 + [2000.0] * 3)


def task_gains(scale: float = 1.0) -> Gains:
    """The task-space gains of the module's table (``scale`` multiplies K, B, L, M)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # J > H²/4, Table I's own choice
        return Gains(K=scale * _RATIO_K * _LAMBDA, B=scale * _RATIO_B * _LAMBDA,
                     L=scale * _RATIO_L * _LAMBDA, M=scale * _LAMBDA, H=0.2, J=0.04,
                     F=np.full(6, 1e6))


class AxisServos:
    """Six servos (36)/(7) on the Cartesian axes whose proxy takes the applied force.

    The servo's own coefficients and state in the joint-space lanes' rows ``CP`` and ``CS``
    (:class:`app.run.joint_control.JointControl`, from ``servo.coefficient_arrays``; its
    ``a1 ... e2`` are views of them), stepped by the compiled laws of
    :mod:`app.run.control_laws_jit`: :meth:`command` gives (36a)-(36d) (SPID: (7)), each axis
    within its F (:func:`app.run.joint_servo_kernel.servo_command_into`); :meth:`commit` the
    proxy update (36e) with the force applied, then ages the state
    (:func:`app.run.joint_servo_kernel.servo_commit_into`). With the force applied equal to
    :meth:`command`'s, the pair is the servo's own ``step``, bit for bit.
    """

    def __init__(self, servo) -> None:
        self.servo = servo
        unused = Admittance(1.0, 1.0, servo.dt, 6)  # the kernel's layout has one; not stepped
        unused.reset(np.zeros(6))
        self._k = JointControl(servo, unused)
        self._pending = None

    def reset(self, p_d0: np.ndarray, p0: np.ndarray) -> None:
        """At rest (docs/errata.md): past p_d equal p_d0, past errors equal p_d0 − p0."""
        self.servo.reset(p_d0, p0)
        self._k.load()
        self._pending = None

    def command(self, p_d: np.ndarray, e: np.ndarray) -> np.ndarray:
        """(36a)-(36d) from ``p_d(k)`` and ``e(k)``: the axes' wrench, each within its F."""
        k = self._k
        k.sync()
        p_d = np.array(p_d, dtype=np.float64)
        e = np.array(e, dtype=np.float64)
        out = np.empty((4, k.dof))  # τ, σ, τ*, carry
        servo_command_into(k.CP, k.CS, p_d, e, out)
        self.sigma, self.tau_star = out[1], out[2]
        self._pending = (p_d, e, out)
        return out[0].copy()

    def commit(self, applied: np.ndarray) -> None:
        """(36e) with the force applied on each axis (``s w``); the state aged one sample."""
        k = self._k
        p_d, e, out = self._pending
        self._pending = None
        servo_commit_into(k.CP, k.CS, p_d, e, np.ascontiguousarray(applied, dtype=np.float64),
                          out[3])
        self.servo.sigma, self.servo.tau_star = self.sigma, self.tau_star


class TransposeJacobianLane(ArmLane):
    """Task-space object, Cartesian servos, ``τ = s J(q)ᵀ w`` (module docstring).

    ``F_joint`` is the joints' bound [N·m]; after a step ``scale`` is ``s``, ``wrench`` the
    applied ``s w`` and ``jacobian`` the ``J(q)`` it was mapped with; ``q_log`` holds the
    joint angles of every step since the reset (the trace's ``p`` is the tool's pose).
    """

    def __init__(self, name: str, servo, admittance: CartesianAdmittance, plant: Arm,
                 f_d=None) -> None:
        super().__init__(name=name, servo=servo, admittance=admittance, plant=plant,
                         f_d=f_d if f_d is not None else (lambda t: 0.0))
        if servo.dof != 6:
            raise ValueError("the transpose-Jacobian lane needs a 6-axis servo (dof = 6)")
        self.F_joint = None

    def _pose(self):
        arm = self.plant
        J = pin.computeFrameJacobian(arm.model, self._data, arm.q, arm.tool_frame_id,
                                     pin.LOCAL_WORLD_ALIGNED).reshape(6, -1)  # also n = 1
        M = self._data.oMf[arm.tool_frame_id]
        return J, M.translation.copy(), M.rotation.copy()

    def reset(self) -> None:
        arm = self.plant
        self._data = arm.model.createData()
        J, x, R = self._pose()
        self.admittance.reset(x, R)
        self._theta = np.zeros(3)  # Σ T ω_d: the rotation axes' p_d
        self.axes = AxisServos(self.servo)
        p_d = np.concatenate([x, self._theta])
        self.axes.reset(p_d, p_d)
        self.diverged = False
        self.last = StepSample.zeros(arm.dof)
        self._out = None
        self.scale, self.wrench, self.jacobian = 1.0, np.zeros(6), J
        self.q_log: list[np.ndarray] = []  # q(k) per step: p records the tool's 6 coordinates

    def step(self, t: float) -> StepSample:
        arm = self.plant
        if self.F_joint is None:
            raise RuntimeError("set lane.F_joint (the joints' bound, N·m) before stepping")
        T = self.servo.dt
        self.q_log.append(arm.q.copy())
        f = arm.f_sensor.copy()
        x_d, R_d = self.admittance.step(f)
        self._theta = self._theta + T * self.admittance.w_d
        J, x, R = self._pose()
        e = np.concatenate([x_d - x, log3(R_d @ R.T)])
        p_d = np.concatenate([x_d, self._theta])
        w = self.axes.command(p_d, e)
        tau = J.T @ w
        over = np.max(np.abs(tau) / self.F_joint)
        s = 1.0 / over if over > 1.0 else 1.0
        tau = tau * s
        self.axes.commit(s * w)
        self.scale, self.wrench, self.jacobian = s, s * w, J
        arm.step(tau)
        sat = np.abs(tau) >= self.F_joint * (1 - 1e-9)
        sample = StepSample(p=p_d - e, p_d=p_d, tau=tau, f=arm.measured_force(),
                            f_d=np.zeros(6), sigma=self.axes.sigma.copy(), saturated=sat)
        self.last = sample
        if not arm.is_finite():
            self.diverged = True
        return sample


def make_jt_lane(variant: str, joint_F, task_object, *, gains: Gains | None = None,
                 arm_params: ArmParams | None = None, hand: HandParams | None = None,
                 name: str | None = None, dt: float = DT) -> TransposeJacobianLane:
    """One transpose-Jacobian lane: servo ``variant`` on the six Cartesian axes
    (:func:`task_gains` by default), the joints' bound ``joint_F`` [N·m], the object
    :class:`app.run.task_space.TaskObject`."""
    arm = Arm(arm_params or ArmParams(), dt=dt, hand=SpringHand(hand or HandParams()))
    servo = make_controller(variant, gains or task_gains(), dt, 6)
    lane = TransposeJacobianLane(name or LABELS.get(variant, variant), servo,
                                 task_object.admittance(dt), arm)
    lane.F_joint = np.broadcast_to(np.asarray(joint_F, float), (arm.nv,)).copy()
    lane.reset()
    return lane


__all__ = ["AxisServos", "TransposeJacobianLane", "make_jt_lane", "task_gains"]
