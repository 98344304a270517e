"""Task-space lanes: a Cartesian virtual object on the arm, IK to joint targets, six servos.

The extension the paper's conclusion leaves open ("define the virtual object dynamics in
the task space ... inverse kinematics-based implementation with appropriate singularity
management"). At sample k (docs/design.md's order):

1. the arm reports ``q(k)`` and the sensor's 3-D force ``f(k)`` (robot -> hand and
   environment, world axes);
2. the virtual object :class:`controllers.CartesianAdmittance` steps (40) per axis on
   ``f(k)`` and the torque ``n = (R_d r) × f`` of the grasp offset ``r`` (zero by default:
   the simulated hand pulls at the tool point, so it applies no torque and the object
   keeps its orientation);
3. :class:`app.run.task_ik.DifferentialIK` takes one damped-least-squares step from
   ``q_d(k−1)`` toward the object's pose. If the new ``q_d`` misses the pose by more than
   the hold tolerances (out of the workspace, on a joint limit, too fast for the joint
   velocity limits, or deep in a singularity), the object is *held* at the reached pose
   ``FK(q_d(k))``, or as near the target as the hold tolerances allow
   (:func:`app.run.task_ik.hold_pose`), with the velocity the arm achieved: no drift
   beyond the workspace and no wind-up, the rule of a joint limit for a joint-space
   virtual object. (Snapped onto the reached pose itself, the damped IK's lag near a
   singularity grew past the tolerance again within a few samples: a hold every few
   samples, each a kink in ``q_d`` that the acceleration feedforward's ``M/T²`` turned
   into ``±F`` on every joint, and the stretched arm folded.)
4. each joint's servo (36)/(7) tracks ``q_d,j(k)`` unchanged, as in the joint-space lanes;
5. the arm integrates ``τ(k)``.

:class:`TaskSpaceLane` is an :class:`app.run.arm_lanes.ArmLane`, so
:func:`app.run.arm_lanes.run_arm` steps and records it like a joint-space lane (``p_d`` is
``q_d``, ``f`` is ``J(q)ᵀ f`` as there). With the arm's numba backend the whole sample is one
compiled call (:func:`app.run.task_kernel.task_lane_sample`) after ``crba`` +
``nonLinearEffects``; otherwise (numpy backend, a sensor model, other environments) the
reference objects above are stepped one by one. Both compute the same laws (tested).
"""

from __future__ import annotations

import dataclasses
from typing import Callable, Sequence

import numpy as np
import pinocchio as pin

from app.run import kernel_buffers as kb
from app.run import task_kernel as _tk
from app.run.arm_lanes import DT, ArmLane, JointControl
from app.run.loop import Lane, StepSample
from app.run.task_ik import DifferentialIK, IKParams, hold_pose
from controllers import (
    LABELS,
    Admittance,
    CartesianAdmittance,
    Gains,
    log3,
    make_controller,
    torque_about_tool,
)
from plants import numba_cache
from plants.arm import Arm, ArmParams
from plants.arm_buffers import (
    ENV_GIVEN,
    EP_KIND,
)
from plants.hand import HandParams, SpringHand
from plants.sensor import ForceSensor, SensorParams

#: Default task-space virtual object: m_t [kg], b_t [N·s/m], m_r [kg·m²], b_r [N·m·s/rad].
DEFAULT_OBJECT = (40.0, 200.0, 0.4, 2.0)
# Why this heavy: Table I's torque bounds give the UR5 about 1 m/s² at the tool; a 0.2 s
# velocity time constant (m/b) and 40 kg keep a 100 N hand pull below that, so a drag is
# followed in a straight line while unsaturated (the app's acceptance: <= 10 % lateral
# deviation over a 10 cm step of the hand). The joint-space object of Table I is ~1-4 kg
# seen at the tool and saturates the joints almost all the time, as in the paper.


@dataclasses.dataclass(frozen=True)
class TaskObject:
    """Parameters of the task-space virtual object (each one number or a 3-diagonal).

    Attributes:
        m_t: mass [kg].
        b_t: damping [N·s/m].
        m_r: rotational inertia [kg·m²].
        b_r: rotational damping [N·m·s/rad].
        grasp_offset: where the hand acts, from the tool point, in the object's axes [m].
    """

    m_t: object = DEFAULT_OBJECT[0]
    b_t: object = DEFAULT_OBJECT[1]
    m_r: object = DEFAULT_OBJECT[2]
    b_r: object = DEFAULT_OBJECT[3]
    grasp_offset: tuple = (0.0, 0.0, 0.0)

    def admittance(self, dt: float) -> CartesianAdmittance:
        """A fresh :class:`controllers.CartesianAdmittance` (validates the values)."""
        return CartesianAdmittance(self.m_t, self.b_t, self.m_r, self.b_r, dt)


_ZERO6 = np.zeros(6)


def _wrench(value) -> np.ndarray:
    """A desired-wrench schedule value (0, (3,) force or (6,) force and torque) as (6,)."""
    a = np.asarray(value, dtype=np.float64).reshape(-1)
    if a.size == 1:
        return np.full(6, float(a[0])) if a[0] != 0 else _ZERO6
    if a.size == 3:
        return np.concatenate([a, np.zeros(3)])
    if a.size == 6:
        return np.ascontiguousarray(a)
    raise ValueError(f"a task-space f_d must be 3 (force) or 6 (force, torque) numbers, "
                     f"got {a.size}")


class TaskSpaceLane(ArmLane):
    """One servo scheme on the arm with a task-space virtual object (module docstring).

    ``admittance`` is a :class:`controllers.CartesianAdmittance`; ``f_d(t)`` returns the
    desired wrench (0, 3 or 6 numbers). ``ik`` is the :class:`DifferentialIK`,
    ``grasp_offset`` the point where the hand acts. After each step ``q_d``, ``held`` (the
    object was held this sample), ``velocity_scaled``, ``damping`` and ``residual`` tell
    what the IK did. Gains (``servo.gains = ...``), object parameters
    (``admittance.set_params``) and ``ik.params`` may change live.
    """

    def __init__(self, name: str, servo, admittance: CartesianAdmittance, plant: Arm,
                 f_d: Callable[[float], object] | None = None, ik: DifferentialIK | None = None,
                 grasp_offset=(0.0, 0.0, 0.0)) -> None:
        super().__init__(name=name, servo=servo, admittance=admittance, plant=plant,
                         f_d=f_d if f_d is not None else (lambda t: 0.0))
        if not isinstance(admittance, CartesianAdmittance):
            raise TypeError("a task-space lane needs a controllers.CartesianAdmittance")
        if plant.dof != plant.nv:
            raise ValueError("a task-space lane moves every joint: use mode 'joint_space' arms")
        self.ik = ik or DifferentialIK(plant.model, plant.tool_frame_id, servo.dt)
        r = np.asarray(grasp_offset, dtype=float).reshape(-1)
        if r.shape != (3,) or not np.all(np.isfinite(r)):
            raise ValueError(f"grasp_offset must be 3 finite numbers [m], got {grasp_offset!r}")
        self.grasp_offset = r
        self.q_d = plant.position()

    # -- state ----------------------------------------------------------------------------
    def reset(self) -> None:
        """Start at rest on the arm's configuration: ``q_d = q``, the object at ``FK(q)``."""
        arm = self.plant
        q0 = arm.position()
        x0, R0 = self.ik.pose(q0)
        self.admittance.reset(x0, R0)
        self.servo.reset(q0, q0)
        self.diverged = False
        self.last = StepSample.zeros(arm.dof)
        self._backend = getattr(arm, "backend", None)
        self._dummy = Admittance(1.0, 1.0, self.servo.dt, arm.dof)
        self._dummy.reset(q0)
        self.kernel = JointControl(self.servo, self._dummy, self._backend)
        self._zero = np.zeros(arm.dof)
        self._fused = (bool(getattr(arm, "compiled", False)) and getattr(arm, "substeps", 0) == 1
                       and arm.buffers.KIN is not None)
        self._out = None
        self._fd_key = self._fd = None
        self._wd_key = None  # the wrench last copied into WD
        self.q_d = q0.copy()
        self._qd_moved = False
        self.held = self.velocity_scaled = False
        self.damping = 0.0
        self.residual = 0.0
        self.hold_count = 0
        n = arm.nv
        # one buffer T for the compiled sample (task_kernel.task_layout), its sections views
        lay = _tk.task_layout(n)
        self.T = T = np.zeros(lay["size"][0])
        T[0] = n
        for name in _tk.TASK_SECTIONS:
            o, shape = lay[name]
            setattr(self, name, T[o : o + int(np.prod(shape))].reshape(shape))
        self.QD[:] = q0
        if self._fused:
            _tk.pose_jacobian(arm.buffers.KIN, arm.buffers.FP, self.QD, self.PQ[:3],
                              self.PQ[3:].reshape(3, 3), self.JQ)
        self._load_object()
        self._tp_key = None
        self.A = None  # the arm's buffer of the compiled sample (ArmLane._pack)
        self._packed = None
        self._tgt_key, self._tgt = None, None

    def _load_object(self) -> None:
        """Copy the object's state into ``TS`` and point the object at it (views)."""
        adm, TS = self.admittance, self.TS
        TS[kb.TS_X_D : kb.TS_X_D + 3] = adm.x_d
        TS[kb.TS_R_D : kb.TS_R_D + 9] = np.asarray(adm.R_d).reshape(9)
        TS[kb.TS_V_D : kb.TS_V_D + 3], TS[kb.TS_W_D : kb.TS_W_D + 3] = adm.v_d, adm.w_d
        adm.x_d = TS[kb.TS_X_D : kb.TS_X_D + 3]
        adm.R_d = TS[kb.TS_R_D : kb.TS_R_D + 9].reshape(3, 3)
        adm.v_d, adm.w_d = TS[kb.TS_V_D : kb.TS_V_D + 3], TS[kb.TS_W_D : kb.TS_W_D + 3]
        self._views = (adm.x_d, adm.R_d, adm.v_d, adm.w_d)

    def _object_stale(self) -> bool:
        adm, v = self.admittance, self._views
        return (adm.x_d is not v[0] or adm.R_d is not v[1] or adm.v_d is not v[2]
                or adm.w_d is not v[3])

    def _parameters(self) -> None:
        """``TP`` and ``JL`` from the object's coefficients and the IK's parameters."""
        adm, ik = self.admittance, self.ik
        k = self._tp_key  # the objects TP and JL were made from (replaced, not edited, live)
        ca, cb = adm.coefficient_arrays
        if (k is not None and k[0] is ca and k[1] is cb and k[2] is ik.params
                and k[3] == ik.dt and k[4] is ik.lower and k[5] is ik.upper
                and k[6] is ik.velocity_limit and k[7] is self.grasp_offset):
            return
        key = (ca, cb, ik.params, ik.dt, ik.lower, ik.upper, ik.velocity_limit,
               self.grasp_offset)
        p, TP, JL = ik.params, self.TP, self.JL
        TP[kb.TP_C_A : kb.TP_C_A + 6], TP[kb.TP_C_B : kb.TP_C_B + 6] = ca, cb
        TP[kb.TP_T], TP[kb.TP_LAMBDA_MAX] = self.servo.dt, p.damping
        TP[kb.TP_EPS] = p.singular_threshold
        TP[kb.TP_HOLD_TRANSLATION], TP[kb.TP_HOLD_ROTATION] = p.hold_translation, p.hold_rotation
        TP[kb.TP_GRASP : kb.TP_GRASP + 3] = self.grasp_offset
        TP[kb.TP_MAX_TRANSLATION], TP[kb.TP_MAX_ROTATION] = p.max_translation, p.max_rotation
        JL[0], JL[1] = ik.lower, ik.upper
        JL[2] = ik.velocity_limit * p.velocity_scale * ik.dt
        self._tp_key = key

    # -- one sample -------------------------------------------------------------------------
    def step(self, t: float) -> StepSample:
        """Steps 1-5 of the module docstring at time ``t``."""
        arm = self.plant
        wd = self.f_d(t)
        if wd is not self._fd_key:  # the default schedule returns the same object
            self._fd_key, self._fd = wd, _wrench(wd)
        wd = self._fd
        key = arm.buffers.ep_key
        EP = (arm.buffers.EP if key[0] is arm.environment and key[1] is arm.hand.params
              else arm.interaction_params())
        if (self._fused and EP[EP_KIND] != ENV_GIVEN and arm.sensor_read is None
                and getattr(self.servo, "_bumpless_old", None) is None):  # see ArmLane.step
            return self._step_fused(arm, wd, EP)
        return self._step_reference(arm, wd)

    def _step_fused(self, arm: Arm, wd: np.ndarray, EP: np.ndarray) -> StepSample:
        """The whole sample in one compiled call on the lane's buffers (C, T, A), after
        pinocchio's two calls on the buffer's q and v (as :meth:`ArmLane.step`)."""
        k = self.kernel
        if k.servo is not self.servo:
            self.kernel = k = JointControl(self.servo, self._dummy, self._backend)
        s = self.servo
        if k.synced_gains is not s.effective_gains or k.stale():
            k.sync()
        if self._object_stale():
            self._load_object()
        if self._qd_moved:  # the reference path stepped last
            self._qd_moved = False
            self.QD[:] = self.q_d
            _tk.pose_jacobian(arm.buffers.KIN, arm.buffers.FP, self.QD, self.PQ[:3],
                              self.PQ[3:].reshape(3, 3), self.JQ)
        self._parameters()
        if wd is not self._wd_key:
            self.WD[:] = wd
            self._wd_key = wd
        if self._pack_stale(arm):  # ArmLane's
            self._pack()  # the arm's arrays were replaced (reset, q = ..., step): pack them
        M, nle, tgt, has_target = self._sample_inputs(arm)  # ArmLane's
        out = np.empty((8, arm.dof))
        status = _tk.task_lane_sample(k.C, self.T, self.A, M, nle, tgt, has_target, out)
        arm.buffers.status = status
        k.results = out  # p_d, sigma, tau_star: rows of out (servo.sigma is not written, as in
        # ArmLane.step: the sample and lane.kernel have them)
        self.q_d = self.QD.copy()
        last = self.TS[kb.TS_HELD : kb.TS_RESIDUAL + 1].tolist()
        held, scaled, self.damping, _, _, self.residual = last
        self.held, self.velocity_scaled = held != 0.0, scaled != 0.0
        self.hold_count += held != 0.0
        return self._kernel_sample(out, status)

    def _step_reference(self, arm: Arm, wd: np.ndarray) -> StepSample:
        """The same sample with the reference objects (controllers + DifferentialIK)."""
        adm, ik, T = self.admittance, self.ik, self.servo.dt
        self._out = None
        p = arm.position()
        f = arm.f_sensor.copy()
        f_joint = arm.measured_force()
        n = torque_about_tool(f, adm.R_d @ self.grasp_offset)
        x_prev, R_prev = ik.pose(self.q_d)
        x_d, R_d = adm.step(f, wd[:3], n, wd[3:])
        st = ik.step(self.q_d, x_d, R_d)
        if not st.reachable:
            p_ik = ik.params
            x_h, R_h = hold_pose(x_d, R_d, st.x, st.R, p_ik.hold_translation, p_ik.hold_rotation)
            adm.hold(x_h, R_h, (st.x - x_prev) / T, log3(st.R @ R_prev.T) / T)
        self.q_d = st.q
        self._qd_moved = True
        self.held, self.velocity_scaled = not st.reachable, st.velocity_scaled
        self.damping = st.damping
        self.residual = float(np.linalg.norm(st.residual))
        self.hold_count += self.held
        tau = self.servo.step(self.q_d, p)
        arm.step(tau)
        J6 = ik.jacobian(self.q_d)
        F = self.servo.effective_gains.F
        sample = StepSample(p=p, p_d=self.q_d.copy(), tau=tau, f=f_joint, f_d=J6.T @ wd,
                            sigma=np.asarray(self.servo.sigma).copy(),
                            saturated=np.abs(tau) >= np.asarray(F) * (1 - 1e-12))
        self.last = sample
        if not arm.is_finite():
            self.diverged = True
        return sample

    # -- for the app and the experiment -------------------------------------------------------
    def object_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """The virtual object's pose ``(x_d, R_d)`` (copies)."""
        adm = self.admittance
        return np.array(adm.x_d, float), np.array(adm.R_d, float)


def make_task_lane(variant: str, gains: Gains, virtual_object: TaskObject | tuple | None = None,
                   *, arm_params: ArmParams | None = None, environment=None,
                   hand: HandParams | None = None, sensor: SensorParams | None = None,
                   ik: IKParams | None = None, f_d: Callable[[float], object] | None = None,
                   name: str | None = None, dt: float = DT,
                   backend: str | None = None) -> TaskSpaceLane:
    """One task-space lane: a fresh :class:`~plants.arm.Arm` at rest, servo ``variant``.

    Args:
        variant: one of ``controllers.VARIANTS``.
        gains: per-joint :class:`~controllers.Gains` (the servos are the joint-space ones).
        virtual_object: :class:`TaskObject` or ``(m_t, b_t, m_r, b_r)``.
        arm_params: the arm (its mode must be ``"joint_space"``).
        ik: :class:`app.run.task_ik.IKParams` (default: ``IKParams()``).
        The rest as :func:`app.run.arm_lanes.make_arm_lane`.
    """
    obj = virtual_object if isinstance(virtual_object, TaskObject) else (
        TaskObject(*virtual_object) if virtual_object is not None else TaskObject())
    arm = Arm(arm_params or ArmParams(), dt=dt, environment=environment,
              hand=SpringHand(hand or HandParams()),
              sensor=ForceSensor(sensor, dt) if sensor is not None else None, backend=backend)
    if arm.backend == "numba":
        warm_task_kernels()
    solver = DifferentialIK(arm.model, arm.tool_frame_id, dt, ik or IKParams())
    return TaskSpaceLane(name=name or LABELS.get(variant, variant),
                         servo=make_controller(variant, gains, dt, arm.dof),
                         admittance=obj.admittance(dt), plant=arm, f_d=f_d, ik=solver,
                         grasp_offset=obj.grasp_offset)


def make_task_lanes(variants: Sequence[str], gains: Gains, virtual_object=None,
                    **kwargs) -> list[Lane]:
    """:func:`make_task_lane` for each variant (each lane its own arm)."""
    return [make_task_lane(v, gains, virtual_object, **kwargs) for v in variants]


def warm_task_kernels() -> None:
    """Compile (or load from numba's cache) the task-space kernels once per process."""
    if _tk.AVAILABLE:
        numba_cache.warm_once(_tk)


def orientation_drift(arm_or_model, frame_id: int | None, q: np.ndarray) -> np.ndarray:
    """Angle [rad] between the tool's orientation at each row of ``q`` (n, nv) and at ``q[0]``."""
    model = arm_or_model.model if hasattr(arm_or_model, "model") else arm_or_model
    if frame_id is None:
        frame_id = arm_or_model.tool_frame_id
    data = model.createData()
    out = np.empty(len(q))
    R0 = None
    for i, qi in enumerate(np.asarray(q, float)):
        pin.framesForwardKinematics(model, data, qi)
        R = data.oMf[frame_id].rotation
        if R0 is None:
            R0 = R.copy()
        out[i] = float(np.linalg.norm(pin.log3(R @ R0.T)))
    return out


__all__ = ["DEFAULT_OBJECT", "TaskObject", "TaskSpaceLane", "make_task_lane", "make_task_lanes",
           "orientation_drift"]
