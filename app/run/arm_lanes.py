"""Lanes for the arm: joint-space admittance (Sec. V-E), one servo and virtual object per joint.

Each joint j has its own virtual object ``m_j p̈_d,j = −b_j ṗ_d,j − (J(q)ᵀ f)_j + f_d,j``
(corrected (40)) and its own servo (36) or (7) with per-joint gains. Servo, admittance and
plant all work on ``(dof,)`` arrays, so a step has no Python loop over joints.

:func:`run_arm` is :func:`app.run.loop.run` for arm lanes with preallocated buffers, a
scripted hand and the task-space signals (tool point, 3-D force, hand target) recorded in
``Trace.extra``; it calls the same methods in the same order, so it gives the same traces.
"""

from __future__ import annotations

from typing import Callable, Sequence

import numpy as np
import pinocchio as pin

from app.run import joint_servo_kernel as _kernel
from app.run.joint_control import JointControl, _as_row  # noqa: F401 - importable from here
from app.run.loop import DivergedError, Lane, StepSample, Trace, start
from controllers import LABELS, Admittance, Gains, make_controller
from plants.arm import Arm, ArmParams
from plants.arm_buffers import (
    ENV_GIVEN,
    EP_KIND,
)
from plants.hand import HandParams, SpringHand
from plants.sensor import ForceSensor, SensorParams

DT = 1e-3



class KernelSample(StepSample):
    """A :class:`app.run.loop.StepSample` read from the compiled sample's output block
    ``block`` (8, dof): the signals are its rows (p, p_d, τ, f, f_d, σ, τ*), made on access,
    and ``saturated`` is row 7 (the flags as 1.0 / 0.0) ``!= 0``. Each step writes a fresh
    block, so a sample keeps its values."""

    __slots__ = ("block",)

    def __init__(self, block: np.ndarray) -> None:  # noqa: D107
        self.block = block

    p = property(lambda self: self.block[0])
    p_d = property(lambda self: self.block[1])
    tau = property(lambda self: self.block[2])
    f = property(lambda self: self.block[3])
    f_d = property(lambda self: self.block[4])
    sigma = property(lambda self: self.block[5])
    saturated = property(lambda self: self.block[7] != 0.0)


_new = object.__new__


class ArmLane(Lane):
    """A :class:`app.run.loop.Lane` whose step runs :class:`JointControl` (same signals).

    With the numba backend of :class:`~plants.arm.Arm` (one substep, ideal sensor, a
    revolute chain and a wall / pole / no environment) the whole sample is one compiled
    call after pinocchio's ``crba`` + ``nonLinearEffects``:
    :func:`app.run.joint_servo_kernel.lane_sample` (admittance, servo, limits, friction,
    integration, tool kinematics, hand, contact, ``Jᵀ f``) on the lane's two preallocated
    buffers, the kernel's ``C`` and the plant buffer ``A`` (:meth:`_pack`), which it updates
    in place: while the lane runs, the arm's state arrays ``_X``, ``_JF``, ``_O``, ``_J6`` are
    views of ``A`` (the arm's public attributes are copies, so nobody sees them change). If
    anything replaces one of them (``arm.q = ...``, ``arm.reset()``, ``arm.step()``) the lane
    packs the new values at its next step. Otherwise :func:`app.run.joint_servo_kernel.lane_step`,
    then the arm's own observation. A step returns a :class:`KernelSample`; ``σ`` and ``τ*``
    are in it and in ``lane.kernel.sigma``, ``tau_star`` (the servo object's own ``sigma``
    and ``tau_star`` are left to its own :meth:`step`).
    A servo or admittance object swapped in live (``lane.servo = ...``) is picked up at
    the next step, as are new gains and virtual-object parameters.

    At :meth:`reset` an admittance without limits of its own gets the arm's URDF position
    and velocity limits (:func:`limit_virtual_object`), so the virtual object never runs
    past a joint limit the robot cannot follow (a departure from (40), documented in
    :mod:`controllers.admittance`). ``lane.urdf_limits = False`` keeps the paper's
    unlimited (40) (Experiment IV as published).
    """

    #: Give the virtual object the arm's URDF limits at reset (see the class docstring).
    urdf_limits: bool = True
    #: Its speed limit [rad/s] (scalar or per joint) instead of the URDF's (None: URDF's).
    v_max = None

    def reset(self) -> None:
        super().reset()
        arm = self.plant
        adm = self.admittance
        if self.urdf_limits and not (adm.has_position_limits or adm.has_speed_limit):
            limit_virtual_object(adm, arm, self.v_max)
        self._backend = getattr(arm, "backend", None)
        self.kernel = JointControl(self.servo, self.admittance, self._backend)
        self._zero = np.zeros(arm.dof)
        self._fused = bool(getattr(arm, "compiled", False)) and getattr(arm, "substeps", 0) == 1
        self._out = None
        self._fd_key = self._fd = None
        self._fd_kernel = None  # the kernel whose fd row holds _fd
        self.A = None  # the plant buffer of lane_sample (built by _pack)
        self._packed = None
        self._tgt_key, self._tgt = None, None

    def _pack(self) -> None:
        """Build the plant buffer ``A`` from the arm's arrays (copies) and make the arm's
        state arrays views of it (:func:`app.run.joint_servo_kernel.arm_layout`)."""
        arm = self.plant
        EP = arm.interaction_params()
        KIN, FP = arm.buffers.KIN, arm.buffers.FP
        lay = _kernel.arm_layout(arm.nv, arm.dof, KIN.shape[0], EP.size)
        A = np.zeros(lay["size"][0])
        A[: _kernel.N_HEAD] = arm.nv, arm.dof, KIN.shape[0], EP.size
        views = {}
        for name in _kernel.ARM_SECTIONS:
            o, shape = lay[name]
            views[name] = A[o : o + int(np.prod(shape))].reshape(shape)
        b = arm.buffers
        src = {"PP": b.PP, "X": b.X, "JF": b.JF, "EP": EP, "OB": b.O, "J": b.J6[:3], "KIN": KIN,
               "FP": FP}
        for name, arr in src.items():
            views[name][...] = arr
        b.PP, b.KIN, b.FP = views["PP"], views["KIN"], views["FP"]
        b.X, b.JF, b.O, b.J6 = views["X"], views["JF"], views["OB"], views["J"]
        self.A = A
        self._packed = (arm, views["X"], views["JF"], views["OB"], views["J"], EP)
        # pinocchio's arguments: the dynamics model and data, the state's rows (in place)
        self._pin = (arm.dyn_model, arm.dyn_data, views["X"][0], views["X"][1])
        self._rest_skip = arm.gravity_free

    def _pack_stale(self, arm) -> bool:
        """The arm's arrays were replaced since :meth:`_pack` (reset, ``q = ...``, a step of
        its own, a new environment or hand parameters), or there is no pack yet."""
        pk, b = self._packed, arm.buffers
        key = b.ep_key
        return (pk is None or pk[0] is not arm or b.X is not pk[1] or b.JF is not pk[2]
                or b.O is not pk[3] or b.J6 is not pk[4] or key[0] is not arm.environment
                or key[1] is not arm.hand.params or b.EP is not pk[5])

    def _fk_ok(self, arm) -> bool:
        """:func:`app.run.joint_servo_kernel.lane_sample` applies: a revolute chain, an ideal sensor
        and an environment the kernel knows (``EP[EP_KIND] != ENV_GIVEN``)."""
        EP = arm.interaction_params()
        return arm.buffers.KIN is not None and EP[EP_KIND] != ENV_GIVEN and arm.sensor_read is None

    def step(self, t: float) -> StepSample:
        """Steps 1-4 of :mod:`app.run.loop` with the fused kernel."""
        if getattr(self.servo, "_bumpless_old", None) is not None:
            # the first sample after a gain change with retune = "bumpless": the servo's
            # own step applies the rule (controllers.retune); the kernel reloads after it
            return Lane.step(self, t)
        k = self.kernel
        s, adm = self.servo, self.admittance
        if k.servo is not s or k.adm is not adm:
            self.kernel = k = JointControl(s, adm, self._backend)
        f_d = self.f_d(t)
        if not self._fused:
            return self._step_modular(k, f_d)
        views, ak = k.bound_views, k.adm_params
        if (k.synced_gains is not s.effective_gains or views is None or s.pd1 is not views[0]
                or adm.v_d is not views[1] or ak[0] is not adm.m or ak[1] is not adm.b
                or ak[2] is not adm.limits):
            k.sync()  # new gains or virtual object, or a servo stepped / reset directly
        if f_d is not self._fd_key:  # the default schedule returns the same array
            self._fd_key, self._fd = f_d, _as_row(f_d, k.dof)
            self._fd_kernel = None
        arm = self.plant
        if self._pack_stale(arm):
            if not self._fk_ok(arm):
                return self._step_split(k)
            self._pack()  # the arm's arrays were replaced (reset, q = ..., step): pack them
        if self._fd_kernel is not k:
            k.fd[:] = self._fd
            self._fd_kernel = k
        # the whole sample in one call on the lane's buffers: control, dynamics, kinematics,
        # forces; before it pinocchio's two calls on the buffer's q and v
        M, nle, tgt, has_target = self._sample_inputs(arm)
        out = np.empty(k.out_shape)
        status = _kernel.lane_sample(k.C, self.A, M, nle, tgt, has_target, out)
        arm.buffers.status = status
        k.results = out  # p_d, sigma, tau_star: rows of out
        return self._kernel_sample(out, status)

    def _kernel_sample(self, out: np.ndarray, status: int) -> KernelSample:
        """The sample of a compiled step's output block ``out`` (kept as the lane's last);
        the lane diverged when the step's ``status`` has bit 0 clear."""
        sample = _new(KernelSample)
        sample.block = out
        self.last, self._out = sample, out
        if not status & 1:
            self.diverged = True
        return sample

    def _sample_inputs(self, arm):
        """What the compiled sample takes besides the buffers: pinocchio's ``M(q)`` and
        ``n(q, v)`` on the buffer's q and v (``n = 0`` exactly for a gravity-free arm at
        rest), and the hand target as a float64 (3,) array with its flag."""
        dyn, dd, q, v = self._pin
        M = pin.crba(dyn, dd, q)
        st = arm.buffers.status
        if self._rest_skip and st is not None and st & 2:
            nle = arm.buffers.zero_nv
        else:
            nle = pin.nonLinearEffects(dyn, dd, q, v)
        if arm.payload_model is not None:  # the payload's weight, not in the gravity compensation
            nle = nle + arm.payload_gravity(q)
        tgt = arm.hand_target
        if tgt is None:
            return M, nle, arm.buffers.no_target, False
        if tgt is not self._tgt_key:  # a float64 (3,) array is checked once
            self._tgt = arm.hand_target_array()
            self._tgt_key = tgt if self._tgt is tgt else None
        return M, nle, self._tgt, True

    def _step_split(self, k: JointControl) -> StepSample:
        """The sample in two compiled calls (a chain the kernel's kinematics does not know,
        a sensor model or an environment called from Python): control and dynamics, then the
        arm's own observation."""
        arm = self.plant
        if self._fd_kernel is not k:
            k.fd[:] = self._fd
            self._fd_kernel = k
        M, nle = arm.dynamics_terms()
        out = np.empty((8, k.dof))
        X = arm.buffers.X
        Xn = np.empty_like(X)
        b = arm.buffers
        status = _kernel.lane_step(k.CP, k.CS, k.fd, out, out[7], b.PP, b.act, X, Xn, M, nle,
                                   b.JF)
        arm.buffers.X, arm.buffers.status = Xn, status
        arm.observe(True)
        k.results = out
        sample = KernelSample(out)
        self.last, self._out = sample, out
        if not status & 1:
            self.diverged = True
        return sample

    def _step_modular(self, k: JointControl, f_d) -> StepSample:
        """The sample without the fused kernel: kernel step, then the arm's own step."""
        arm = self.plant
        p = arm.position()
        f = arm.measured_force()
        tau = k.step(p, f, f_d)
        arm.step(tau)
        f_d = _as_row(f_d, p.shape[0])
        sample = StepSample(p=p, p_d=k.p_d.copy(), tau=tau, f=f, f_d=f_d, sigma=k.sigma,
                            saturated=np.abs(tau) >= k.tau_sat)
        self.last = sample
        if not arm.is_finite():
            self.diverged = True
        return sample


def limit_virtual_object(admittance: Admittance, arm: Arm, v_max=None) -> None:
    """Give ``admittance`` the URDF position limits and velocity limits of ``arm``'s moving
    joints (``model.lowerPositionLimit``, ``upperPositionLimit``, ``velocityLimit``; a zero or
    non-finite velocity limit counts as none), or the speed limit ``v_max`` [rad/s] instead."""
    act = np.asarray(arm.active)
    if v_max is None:
        vmax = np.asarray(arm.model.velocityLimit, float)[act]
        vmax = np.where(np.isfinite(vmax) & (vmax > 0.0), vmax, np.inf)
    else:
        vmax = np.broadcast_to(np.asarray(v_max, float), act.shape)
    admittance.set_limits(arm.lower[act], arm.upper[act], vmax)


def make_arm_lane(variant: str, gains: Gains, virtual_object: tuple, *,
                  arm_params: ArmParams | None = None, environment=None,
                  hand: HandParams | None = None, sensor: SensorParams | None = None,
                  f_d: Callable[[float], object] | None = None, name: str | None = None,
                  dt: float = DT, backend: str | None = None,
                  urdf_limits: bool = True) -> Lane:
    """One arm lane: a fresh :class:`~plants.arm.Arm` at rest, servo ``variant``, virtual object.

    Args:
        variant: one of ``controllers.VARIANTS``.
        gains: per-joint :class:`~controllers.Gains` (arrays of length ``dof`` or scalars).
        virtual_object: ``(m, b)`` [kg·m², N·m·s/rad], scalars or per-joint arrays.
        arm_params: the arm (default :class:`ArmParams()`: UR5, joint space, compensated).
        environment: task-space contact (``plants.task_env``) or None.
        hand: the spring-damper hand's parameters (default ``HandParams()``).
        sensor: force-sensor parameters (default ideal).
        f_d: desired joint torque schedule ``f_d(t)`` (default 0, as in Exp. IV).
        name: lane name (default the paper's label of ``variant``).
        backend: ``"numba"`` | ``"numpy"`` for the arm and the kernel (default: numba if
            it imports); both compute the same laws.
        urdf_limits: limit the virtual object to the URDF position and velocity limits
            (:attr:`ArmLane.urdf_limits`; False: the paper's unlimited (40)).
    """
    arm = Arm(arm_params or ArmParams(), dt=dt, environment=environment,
              hand=SpringHand(hand or HandParams()),
              sensor=ForceSensor(sensor, dt) if sensor is not None else None, backend=backend)
    dof = arm.dof
    m, b = virtual_object
    zero = np.zeros(dof)
    lane = ArmLane(name=name or LABELS.get(variant, variant),
                   servo=make_controller(variant, gains, dt, dof),
                   admittance=Admittance(m, b, dt, dof), plant=arm,
                   f_d=f_d if f_d is not None else (lambda t: zero))
    lane.urdf_limits = bool(urdf_limits)
    return lane


def make_arm_lanes(variants: Sequence[str], gains: Gains, virtual_object: tuple,
                   **kwargs) -> list[Lane]:
    """:func:`make_arm_lane` for each variant (each lane its own arm)."""
    return [make_arm_lane(v, gains, virtual_object, **kwargs) for v in variants]


EXTRA = ("x", "xdot", "f_sensor", "x_h")


def run_arm(lanes: Sequence[Lane], duration: float, dt: float = DT, hand_motion=None,
            progress: bool | str = False, reset: bool = True, check_every: int = 50) -> list[Trace]:
    """Step arm lanes together; record joint signals and task-space extras.

    Order at sample k (docs/design.md): hand target x_h(t_k) set, then for each lane p(k), f(k)
    read, ``p_d(k) = adm.step(f, f_d)``, ``τ(k) = servo.step(p_d, p)``, ``plant.step(τ)``;
    for an :class:`ArmLane` these are :meth:`ArmLane.step` (its :class:`JointControl`,
    the same laws; with numba one compiled call per sample).

    ``Trace.extra`` holds ``x`` (tool point [m]), ``xdot`` [m/s], ``f_sensor`` (3-D force
    robot -> hand and environment [N]) and ``x_h`` (hand target, NaN when no hand), each
    ``(n, 3)``.

    Raises:
        DivergedError: a lane's arm state became non-finite or ran away.
    """
    n = start(lanes, duration, dt, reset)
    bufs = []
    for lane in lanes:
        d = lane.plant.dof
        buf = {s: np.zeros((n, d)) for s in ("p", "p_d", "tau", "f", "f_d", "sigma")}
        buf.update({s: np.full((n, 3), np.nan) for s in EXTRA})
        bufs.append(buf)
    steps = range(n)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=n, desc=progress if isinstance(progress, str) else "simulating arm",
                   unit="step", unit_scale=True, leave=False, mininterval=0.25)
    times = np.arange(n) * dt
    targets = None
    if hand_motion is not None:
        targets = np.array([hand_motion.target(t) for t in times.tolist()], float).reshape(n, -1)
    fast = [isinstance(lane, ArmLane) for lane in lanes]
    obs = [np.zeros((n, 6, 3)) if f else None for f in fast]  # arm.buffers.O rows before the step
    rec = [np.zeros((n, 8, lane.plant.dof)) if f else None for f, lane in zip(fast, lanes)]
    for k in steps:
        t = k * dt
        target = targets[k] if targets is not None else None
        for lane, buf, is_arm_lane, ob, rc in zip(lanes, bufs, fast, obs, rec):
            arm = lane.plant
            if target is not None:
                arm.hand_target = target
            if is_arm_lane:
                ob[k] = arm.buffers.O
                s = lane.step(t)
                out = lane._out
                if out is not None:  # (8, dof) from ArmLane and the compiled task-space lanes
                    rc[k, : out.shape[0]] = out
                else:
                    rc[k, :6] = s.p, s.p_d, s.tau, s.f, s.f_d, s.sigma
                continue
            p = arm.position()
            f = arm.measured_force()
            f_d = lane.f_d(t)
            buf["x"][k] = arm.x
            buf["xdot"][k] = arm.xdot
            buf["f_sensor"][k] = arm.f_sensor
            p_d = lane.admittance.step(f, f_d)
            tau = lane.servo.step(p_d, p)
            sigma = lane.servo.sigma
            arm.step(tau)
            buf["p"][k], buf["p_d"][k], buf["tau"][k] = p, p_d, tau
            buf["f"][k], buf["f_d"][k], buf["sigma"][k] = f, f_d, sigma
        if k % check_every == check_every - 1 or k == n - 1:
            if bar is not None:
                bar.update(min(check_every, n - bar.n))
            for lane in lanes:
                if not lane.plant.is_finite():
                    lane.diverged = True
                    raise DivergedError(f"lane {lane.name!r} diverged by t = {t:.3f} s")
    for buf, ob, rc in zip(bufs, obs, rec):
        if ob is not None:
            buf["x"][:], buf["xdot"][:], buf["f_sensor"][:] = ob[:, 0], ob[:, 1], ob[:, 5]
            for i, name in enumerate(("p", "p_d", "tau", "f", "f_d", "sigma")):
                buf[name][:] = rc[:, i]
    if targets is not None:
        for buf in bufs:
            buf["x_h"][:] = targets
    if bar is not None:
        bar.close()
    t = np.arange(n) * dt
    out = []
    for lane, buf in zip(lanes, bufs):
        F = np.broadcast_to(np.asarray(lane.servo.effective_gains.F, float), (lane.plant.dof,))
        extra = {s: buf.pop(s) for s in EXTRA}
        saturated = np.abs(buf["tau"]) >= F * (1 - 1e-12)
        out.append(Trace(name=lane.name, t=t, **buf, saturated=saturated, extra=extra))
    return out
