"""A serial arm of example-robot-data simulated with pinocchio at the loop's sample time.

The arm is the plant of Experiment IV (Sec. V-E, joint-space admittance) and of the web app.
pinocchio's ``model``, ``data`` and ``visual_model`` are kept together so the app renders
exactly what is simulated.

Dynamics, one (sub)step of length ``h`` (semi-implicit Euler, friction and viscous
damping implicit)::

    (M(q) + A_rot + h D) v⁺ = (M(q) + A_rot) v + h (τ + τ_ext + τ_lim − n(q, v)) − λ
    q⁺ = q + h v⁺

* ``A_rot`` is the armature, the reflected rotor inertia ``gear_ratio² · rotor_inertia``
  (on the diagonal of M, as pinocchio's ``model.armature``).
* ``D`` is the viscous friction, ``τ_lim`` the soft joint limits (spring-damper beyond the
  URDF limits), ``τ_ext = −J(q)ᵀ f`` with ``f`` the force from the robot to the hand and the
  environment (docs/errata.md's sign), ``n = C(q, v) v + g(q)`` (``g`` only in
  "uncompensated" mode).
* ``λ`` is the Coulomb friction impulse, ``|λ_i| ≤ h F_c,i``, solved exactly and implicitly:
  a joint whose required holding impulse is within its bound gets ``v_i⁺ = 0`` exactly.
  Because joints couple through the mass matrix this is a box-constrained problem; see
  :func:`solve_friction`.

Two implementations of the per-sample arithmetic compute these same laws: the numba
kernels of :mod:`plants.arm_physics` (default when numba imports; compiled once, cached on
disk) and the numpy reference path (``Arm(..., backend="numpy")``, or without numba).

Gravity modes:

* ``"compensated"`` (default): the motor torque is ``τ_servo + g(q)``, the compensation
  being added outside the servo's bound, so the servo's ``|τ| ≤ F`` holds as in the paper.
  Since the compensation is exact, the net dynamics is gravity free; ``motor_torque()``
  reports ``τ + g(q)``.
* ``"zero"``: no gravity at all (motor torque = servo torque).
* ``"uncompensated"``: gravity acts and the servo alone must hold the arm.

Modes: ``"joint_space"`` moves every joint (``dof = nv``); ``"base_joint"`` moves only joint 1
and holds the others exactly (``dof = 1``): the paper's Experiments I-III on the arm.

Defaults (documented choices, all overridable in :class:`ArmParams`):

* ``gear_ratio = 100`` (the HP3J's harmonic drives, Sec. V-A) and rotor inertias of
  6e-4 kg·m² for joints 1-3 and 8e-5 kg·m² for the others, so the armature is 6 kg·m² and
  0.8 kg·m². With the UR5's link inertia at the default pose this makes the effective joint
  inertia ≈ 7.6, 8.6, 6.9, 1.0, 1.0, 0.8 kg·m², the values that Table I's M (8, 8, 8, 1, 1, 1)
  hints at for the paper's robot.
* Coulomb friction 4.4 N·m for joints 1 and 2 (the paper's base joint, Sec. V-A), 2 N·m for
  joint 3 and 1 N·m for the rest, all below Table I's F; viscous 0.5 N·m·s/rad for joints
  1-3 and 0.1 for the rest.
* Soft limits 2e4 N·m/rad and 200 N·m·s/rad beyond the URDF position limits.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from plants import arm_physics as _kernel
from plants import numba_cache
from plants.arm_buffers import (
    ENV_GIVEN,
    EP_F_GIVEN,
    EP_KIND,
    PP_ACTIVE,
    PP_COULOMB,
    PP_LOWER,
    PP_SCALARS,
    PP_UPPER,
    PP_VISCOUS,
    PS_FRICTIONLESS,
    ArmBuffers,
)
from plants.hand import HandParams, SpringHand
from plants.task_env import ground_plane

from .arm_contact import ArmContact
from .arm_friction import solve_friction  # noqa: F401 - importable from plants.arm, as before
from .arm_params import (  # noqa: F401 - importable from plants.arm, as before
    GRAVITY_MODES,
    MODES,
    ArmParams,
    Vector,
    _check_scalar,
    _per_joint,
)
from .arm_reference import ArmReferencePath
from .robots import (  # noqa: F401 - importable from plants.arm, as before
    DEFAULT_Q0,
    LOCKED_JOINTS,
    TOOL_FRAMES,
    ArmParamError,
    default_tool_frame,
    is_robot_file,
    load_robot,
)

_ZERO3 = np.zeros(3)
_ZERO3.setflags(write=False)
_UNSET = object()

#: Implementations of the per-sample arithmetic: the numba kernels of plants.arm_physics,
#: or the numpy reference path (used when numba is not importable).
BACKENDS = ("numba", "numpy")
DEFAULT_BACKEND = "numba" if _kernel.AVAILABLE else "numpy"
def _sensor_reader(sensor):
    """Return ``read(f) -> f_measured`` for a sensor (``plants.sensor.ForceSensor``)."""
    if sensor is None:
        return None
    if getattr(sensor, "is_ideal", False):
        return None  # the reading equals the true force: skip the copy
    for name in ("measure", "read"):
        fn = getattr(sensor, name, None)
        if callable(fn):
            return fn
    raise ArmParamError(f"sensor {type(sensor).__name__} has no measure(f) method")


def _state_row(row: int, doc: str) -> property:
    """An :class:`Arm` property for row ``row`` of its state array ``buffers.X``: read, a
    copy; set, a new state array with that row replaced (the last step's status cleared)."""

    def get(self) -> np.ndarray:
        return self.buffers.X[row].copy()

    def set_(self, value) -> None:
        X = self.buffers.X.copy()
        X[row] = value
        self.buffers.X, self.buffers.status = X, None

    return property(get, set_, doc=doc)

class Arm(ArmContact, ArmReferencePath):
    """A pinocchio arm with friction, armature, soft limits, hand, environment and sensor.

    Args:
        params: :class:`ArmParams`.
        dt: sample time [s] (one :meth:`step`).
        environment: task-space contact with ``force(x, v) -> f_env`` (3,), the force from
            the robot to the environment (e.g. :mod:`plants.task_env`), or None.
        hand: ``plants.hand.SpringHand`` (its ``params``: stiffness, damping, max_force,
            read at every sample so they can be changed live), or None for the default
            ``HandParams()``. The hand acts while :attr:`hand_target` is not None.
        sensor: ``plants.sensor.ForceSensor`` (noise / low-pass on the 3-D force), or None
            (ideal).
        backend: ``"numba"`` (the compiled kernels of :mod:`plants.arm_physics`, the default
            when numba imports) or ``"numpy"`` (the reference path, always available).

    Per sample the numba path calls pinocchio twice: ``crba`` and ``nonLinearEffects`` on
    the dynamics model (gravity free unless "uncompensated"; ``nonLinearEffects`` is
    skipped while the gravity-free arm is at rest, where it is 0). The tool point and its
    world-aligned Jacobian come from :func:`plants.arm_physics.tool_kinematics`, forward
    kinematics on pinocchio's joint placements (equal to ``computeFrameJacobian(...,
    LOCAL_WORLD_ALIGNED)`` to rounding; tested), so ``data`` is not updated by stepping.
    Chains with other joint types use ``computeFrameJacobian``, which also updates
    ``data.oMf`` of the tool frame (so no ``updateFramePlacement``). State and outputs live
    in a few small arrays (:mod:`plants.arm_physics` describes them); the attributes ``q``,
    ``v``, ``lam``, ``J``, ``x``, ``xdot``, ``f_hand``, ``f_env``, ``f_true``, ``f_sensor`` are
    copies of them, so a reference taken before a step keeps its values (a lane's compiled
    sample, :class:`app.run.arm_lanes.ArmLane`, updates the arrays in place).
    """

    def __init__(
        self,
        params: ArmParams | None = None,
        dt: float = 1e-3,
        environment=None,
        hand=None,
        sensor=None,
        backend: str | None = None,
    ) -> None:
        self.params = params = params if params is not None else ArmParams()
        #: The state, parameter and output arrays (:class:`plants.arm_buffers.ArmBuffers`).
        self.buffers = ArmBuffers()
        self.dt = _check_scalar("dt", dt, 0.0, strict=True)
        self.model, self.visual_model, q_ref = load_robot(params.robot)
        self.data = self.model.createData()
        nv = self.nv = self.model.nv
        self.joint_names = [self.model.names[i] for i in range(1, self.model.njoints)]
        frame = params.tool_frame or default_tool_frame(params.robot, self.model)
        if not self.model.existFrame(frame):
            links = [f.name for f in self.model.frames if f.type == pin.FrameType.BODY]
            raise ArmParamError(
                f"tool_frame = {frame!r} is not a frame of {params.robot} (its last links: "
                + ", ".join(links[-8:]) + ")"
            )
        self.tool_frame = frame
        self.tool_frame_id = self.model.getFrameId(frame)

        if params.q0 is not None:
            q0 = np.array(params.q0)
        elif params.robot in DEFAULT_Q0 and len(DEFAULT_Q0[params.robot]) == nv:
            q0 = np.array(DEFAULT_Q0[params.robot])
        else:
            q0 = q_ref.copy()
        if q0.shape != (nv,):
            raise ArmParamError(f"q0 must have {nv} entries for {params.robot}, got {q0.shape[0]}")
        self.q0 = q0

        self.coulomb = _per_joint("coulomb", params.coulomb, nv, 4.4, 1.0)
        if params.coulomb is None and nv >= 3:
            self.coulomb[2] = 2.0
        self.viscous = _per_joint("viscous", params.viscous, nv, 0.5, 0.1)
        from_file = is_robot_file(params.robot)  # a file's own values, zero unless given
        if from_file:
            for attr, given, own in (("coulomb", params.coulomb, self.model.friction),
                                     ("viscous", params.viscous, self.model.damping)):
                if given is None:
                    setattr(self, attr, np.array(own, float))
        if from_file and params.armature is None and params.rotor_inertia is None:
            self.armature = np.array(self.model.armature, float)
        elif params.armature is not None:
            self.armature = _per_joint("armature", params.armature, nv, 0, 0)
        else:
            rotor = _per_joint("rotor_inertia", params.rotor_inertia, nv, 6e-4, 8e-5)
            self.armature = params.gear_ratio**2 * rotor
        self.model.armature[:] = self.armature
        self.payload_model = self._add_payload(float(params.payload))
        self.lower = np.array(self.model.lowerPositionLimit, float)
        self.upper = np.array(self.model.upperPositionLimit, float)
        self._check_limits = params.limit_stiffness > 0 or params.limit_damping > 0
        with np.errstate(invalid="ignore"):  # unbounded joints: ±inf limits never trigger
            self._mid = 0.5 * (self.lower + self.upper)
            self._half = 0.5 * (self.upper - self.lower)
        self._mid = np.where(np.isfinite(self._mid), self._mid, 0.0)

        n_sub = int(params.substeps)
        self._h = self.dt / n_sub
        self.substeps = n_sub
        # Dynamics model: armature + h·D on the diagonal makes viscous friction implicit;
        # gravity dropped when it is compensated exactly (or absent).
        self.dyn_model = pin.Model(self.model)
        self.dyn_model.armature[:] = self.armature + self._h * self.viscous
        if params.gravity != "uncompensated":
            self.dyn_model.gravity.linear[:] = 0.0
        self.dyn_data = self.dyn_model.createData()

        if params.mode == "base_joint":
            self.active = np.array([0])
        else:
            self.active = np.arange(nv)
        self.dof = int(self.active.size)
        self._all_active = self.dof == nv
        self._c = self._h * self.coulomb[self.active]
        self._frictionless = not self._c.any()
        self._hD = self._h * self.viscous

        self.environment = environment
        if hand is None:
            hand = SpringHand()
        self.hand = hand
        self.sensor = sensor
        self.sensor_read = _sensor_reader(sensor)
        if backend is None:
            backend = DEFAULT_BACKEND
        if backend not in BACKENDS:
            raise ArmParamError(f"backend = {backend!r}; allowed: {', '.join(BACKENDS)}")
        if backend == "numba" and not _kernel.AVAILABLE:
            raise ArmParamError("backend = 'numba' needs the numba package (pip install numba)")
        self.backend = backend
        self.compiled = backend == "numba"
        self.buffers.act = np.ascontiguousarray(self.active, dtype=np.int64)
        self.buffers.PP = PP = np.zeros((6, max(nv, 8)))
        PP[PP_COULOMB, : self.dof] = self._c
        PP[PP_VISCOUS, :nv] = self._hD
        PP[PP_LOWER, :nv], PP[PP_UPPER, :nv] = self.lower, self.upper
        PP[PP_SCALARS, : PS_FRICTIONLESS + 1] = (self._h, params.limit_stiffness,
                                                params.limit_damping,
                     float(self._check_limits), float(self._frictionless))
        self.gravity_free = params.gravity != "uncompensated"
        self.buffers.zero_nv = np.zeros(nv)
        self.buffers.no_target = np.zeros(3)
        self.buffers.EP = np.zeros(32)
        self.buffers.ep_key = (_UNSET, _UNSET)
        chain_joints = []
        j = self.model.frames[self.tool_frame_id].parentJoint
        while j > 0:
            chain_joints.append(j)
            j = self.model.parents[j]
        #: Joints whose origins meet the ground (the chain's from the third on).
        self.ground_joints = chain_joints[::-1][2:]
        self.ground = None
        self.set_ground(params.ground)
        self._oMf_tool = self.data.oMf[self.tool_frame_id]  # live reference into data
        PP[PP_ACTIVE, : self.dof] = self.active  # (as floats, for joint_servo_kernel.lane_step_fk)
        chain = _kernel.kinematic_chain(self.model, self.tool_frame_id) if self.compiled else None
        self.buffers.KIN, self.buffers.FP = chain if chain is not None else (None, None)
        self.buffers.X = np.zeros((4, nv))
        self.hand_target: np.ndarray | None = None
        if self.compiled:  # compile, or load from numba's cache, the kernels once per process
            numba_cache.warm_once(_kernel)
        self.reset()

    def _add_payload(self, mass: float):
        """Put ``mass`` at the tool point into the parent link's inertia; return the
        pinocchio model and data of the payload alone, whose generalized gravity is the
        torque the gravity compensation does not see (None when it needs none)."""
        if mass == 0.0:
            return None
        frame = self.model.frames[self.tool_frame_id]
        j = frame.parentJoint
        point = pin.Inertia(mass, np.array(frame.placement.translation, float), np.zeros((3, 3)))
        self.model.inertias[j] = self.model.inertias[j] + point
        if self.params.gravity != "compensated":
            return None  # "uncompensated": in the dynamics model's gravity; "zero": none
        alone = pin.Model(self.model)
        for i in range(alone.njoints):
            alone.inertias[i] = pin.Inertia.Zero()
        alone.inertias[j] = point
        return alone, alone.createData()

    def payload_gravity(self, q) -> np.ndarray | None:
        """The payload's gravity torque at ``q`` [N·m] that acts on the joints on top of
        the dynamics model's (None: no payload, or its weight is already in the model)."""
        if self.payload_model is None:
            return None
        model, data = self.payload_model
        return pin.computeGeneralizedGravity(model, data, np.asarray(q, float))

    # -- state as views of the state array ---------------------------------------------------
    q = _state_row(0, "Configuration [rad], (nv,) (a copy).")
    v = _state_row(1, "Joint velocities [rad/s], (nv,) (a copy).")

    @property
    def lam(self) -> np.ndarray:
        """Coulomb friction impulse of the last step [N·m·s] on the moving joints, (dof,)
        (a copy)."""
        return self.buffers.X[2, : self.dof].copy()

    @lam.setter
    def lam(self, value) -> None:
        self.buffers.X[2, : self.dof] = value

    @property
    def J(self) -> np.ndarray:
        """Translational tool Jacobian (world aligned) at the current state, (3, nv) (a copy)."""
        return self.buffers.J6[:3].copy()

    x = property(lambda self: self.buffers.O[0].copy(), doc="Tool point [m], (3,).")
    xdot = property(lambda self: self.buffers.O[1].copy(), doc="Tool point velocity [m/s], (3,).")
    f_hand = property(lambda self: self.buffers.O[2].copy(), doc="Force robot -> hand [N], (3,).")
    f_env = property(lambda self: self.buffers.O[3].copy(),
                     doc="Force robot -> environment [N], (3,).")
    f_true = property(lambda self: self.buffers.O[4].copy(), doc="f_hand + f_env [N], (3,).")
    f_sensor = property(lambda self: self.buffers.O[5].copy(),
                        doc="Sensor reading of f_true [N], (3,).")
    _f_joint = property(lambda self: self.buffers.JF[1, : self.dof],
                        doc="Jᵀ f_sensor on the moving joints [N·m] (what the servo reads).")

    # -- set-up ----------------------------------------------------------------------------
    def reset(self, q0=None, v0=None) -> None:
        """Put the arm at ``q0`` (default: :attr:`q0`) with velocity ``v0`` (default at rest).

        In base-joint mode only joint 1's velocity is kept. The sensor restarts.
        """
        q = np.array(self.q0 if q0 is None else q0, dtype=float)
        if q.shape != (self.nv,) or not np.all(np.isfinite(q)):
            raise ArmParamError(f"q0 must be {self.nv} finite joint angles")
        v = np.zeros(self.nv) if v0 is None else np.array(v0, dtype=float)
        if v.shape != (self.nv,) or not np.all(np.isfinite(v)):
            raise ArmParamError(f"v0 must be {self.nv} finite joint velocities")
        if not self._all_active:
            held = np.ones(self.nv, bool)
            held[self.active] = False
            v[held] = 0.0
        X = np.zeros((4, self.nv))
        X[0], X[1] = q, v
        self.buffers.X = X
        self.buffers.status = None
        self._tau_full = np.zeros(self.nv)
        self._remember_active_set(v[self.active])
        self.buffers.O = np.zeros((6, 3))
        self.buffers.JF = np.zeros((2, self.nv))
        if self.sensor is not None:
            self.sensor.reset(np.zeros(3))  # 3-D mode, steady state at 0 (no contact at rest)
        self.observe(sample=True)

    def set_ground(self, on: bool) -> None:
        """Switch the floor contact on or off, live (:attr:`ArmParams.ground`)."""
        pr = self.params
        self.ground = (ground_plane(pr.ground_height, pr.ground_stiffness, pr.ground_damping)
                       if on else None)
        self.buffers.ep_key = (_UNSET, _UNSET)  # rebuild EP at the next sample

    def set_hand(self, stiffness: float, damping: float, max_force: float) -> None:
        """Change the hand's spring-damper live (validated ``HandParams``); next sample on."""
        self.hand.params = HandParams(stiffness, damping, max_force)

    # -- observation -------------------------------------------------------------------------
    def observe(self, sample: bool) -> None:
        """Kinematics and interaction forces at the current state (sensor read if sample)."""
        if not self.compiled:
            return self._observe_numpy(sample)
        X = self.buffers.X
        key = self.buffers.ep_key
        if key[0] is self.environment and key[1] is self.hand.params:
            EP = self.buffers.EP
        else:
            EP = self.interaction_params()
        OB = np.empty((6, 3))
        JF = np.empty((2, self.nv))
        ideal = sample and self.sensor_read is None
        if not sample:
            OB[5] = self.buffers.O[5]
            JF[1] = self.buffers.JF[1]
        tgt = self.hand_target
        has = tgt is not None
        tgt = self.hand_target_array()
        if self.buffers.KIN is not None and EP[EP_KIND] != ENV_GIVEN:  # kinematics in the kernel
            J6 = np.empty((3, self.nv))
            b = self.buffers
            _kernel.observe_fk(b.KIN, b.FP, X, J6, tgt, has, EP, b.act, OB, JF, ideal)
        else:
            J6 = pin.computeFrameJacobian(self.model, self.data, X[0], self.tool_frame_id,
                                          pin.LOCAL_WORLD_ALIGNED).reshape(6, -1)  # nv = 1
            xw = self._oMf_tool.translation  # updated by computeFrameJacobian
            if EP[EP_KIND] == ENV_GIVEN:
                EP[EP_F_GIVEN : EP_F_GIVEN + 3] = self.environment.force(xw, J6[:3] @ X[1])
            _kernel.observe_into(J6, xw, X[1], tgt, has, EP, self.buffers.act, OB, JF, ideal)
            if self.ground is not None:  # the ground on the elbow and wrist, by pinocchio
                body = self._ground_body_torque()
                JF[0] += body
                if ideal:
                    JF[1, : self.dof] += body[self.active]
        if sample and self.sensor_read is not None:
            OB[5] = self.sensor_read(OB[4].copy())
            JF[1, : self.dof] = (J6[:3].T @ OB[5])[self.active]
            if self.ground is not None:  # body contacts: in JF[0], not in the 3-D reading
                JF[1, : self.dof] += (JF[0] - J6[:3].T @ OB[4])[self.active]
        self.buffers.J6, self.buffers.O, self.buffers.JF = J6, OB, JF

    def hand_target_array(self) -> np.ndarray:
        """:attr:`hand_target` as a contiguous (3,) float array (zeros when None)."""
        tgt = self.hand_target
        if tgt is None:
            return self.buffers.no_target
        tgt = np.ascontiguousarray(tgt, dtype=np.float64)
        if tgt.shape != (3,):
            raise ArmParamError(f"hand_target must be 3 numbers [m], got shape {tgt.shape}")
        return tgt

    def set_coulomb(self, coulomb) -> None:
        """Change the Coulomb bounds F_c per joint [N·m] from the next step (``params`` keeps
        the original): lets a caller drive a velocity-dependent law such as Stribeck's
        (:mod:`app.logs.record`)."""
        self.coulomb = _per_joint("coulomb", coulomb, self.nv, 0.0, 0.0)
        self._c = self._h * self.coulomb[self.active]
        self._frictionless = not self._c.any()
        self.buffers.PP[PP_COULOMB, : self.dof] = self._c
        self.buffers.PP[PP_SCALARS, PS_FRICTIONLESS] = float(self._frictionless)

    # -- the Plant protocol ------------------------------------------------------------------
    def position(self) -> np.ndarray:
        """Joint angles of the moving joints [rad], shape ``(dof,)`` (servo coordinates)."""
        return self.buffers.X[0, self.active] if not self._all_active else self.buffers.X[0].copy()

    def measured_force(self) -> np.ndarray:
        """``J(q)ᵀ f_sensor`` restricted to the moving joints [N·m] (Sec. V-E), ``(dof,)``."""
        return self._f_joint.copy()

    def step(self, tau) -> None:
        """Apply the servo torque ``τ`` (``(dof,)``, [N·m]) over one sample."""
        if self._all_active:
            tau_full = np.asarray(tau, dtype=np.float64)
            if tau_full.shape != (self.nv,):
                raise ArmParamError(f"tau must have {self.nv} entries, got {tau_full.shape}")
        else:
            tau_full = self._tau_full = self._tau_full.copy()
            tau_full[self.active] = tau
        substep = self._substep_numba if self.compiled else self._substep
        for i in range(self.substeps):
            if i:
                self.observe(sample=False)
            substep(tau_full)
        self.observe(sample=True)

    def dynamics_terms(self):
        """``M(q)`` (with armature + h D) and ``n(q, v)`` of the dynamics model: 2 pinocchio
        calls, 1 while the gravity-free arm is at rest (``n = 0`` there, exactly)."""
        X = self.buffers.X
        M = pin.crba(self.dyn_model, self.dyn_data, X[0])
        if self.gravity_free and self.buffers.status is not None and self.buffers.status & 2:
            nle = self.buffers.zero_nv
        else:
            nle = pin.nonLinearEffects(self.dyn_model, self.dyn_data, X[0], X[1])
        if self.payload_model is not None:
            nle = nle + self.payload_gravity(X[0])
        return M, nle

    def _substep_numba(self, tau: np.ndarray) -> None:
        M, nle = self.dynamics_terms()
        X = self.buffers.X
        Xn = np.empty_like(X)
        tau = np.ascontiguousarray(tau, dtype=np.float64)
        b = self.buffers
        b.status = _kernel.dynamics_into(b.PP, b.act, X, Xn, M, nle, tau, b.JF[0])
        self.buffers.X = Xn

    def is_finite(self) -> bool:
        """False once q or v is non-finite or runs away (|v| > 1e3 rad/s)."""
        if self.buffers.status is not None:  # the numba kernel's check of this step
            return bool(self.buffers.status & 1)
        vv = float(self.v @ self.v)  # NaN fails the comparison too
        return vv < 1e6 and math.isfinite(float(self.q @ self.q))

    # -- extras for the app and the tests ----------------------------------------------------
    def tool_position(self) -> np.ndarray:
        """Tool point in the world frame [m], (3,)."""
        return self.x

    def tool_velocity(self) -> np.ndarray:
        """Tool point velocity [m/s], (3,)."""
        return self.xdot

    def jacobian(self) -> np.ndarray:
        """Translational tool Jacobian (world-aligned) at the current state, (3, nv)."""
        return self.J

    def gravity_torque(self, q=None) -> np.ndarray:
        """``g(q)`` of the arm [N·m], (nv,) (what "compensated" adds to the servo: without
        a payload's weight, which the compensation does not know)."""
        q = self.q if q is None else q
        g = pin.computeGeneralizedGravity(self.model, self.data, q).copy()
        if self.payload_model is not None:
            g -= self.payload_gravity(q)
        return g

    def motor_torque(self, tau) -> np.ndarray:
        """Torque the motors deliver for servo torque ``τ`` (``τ + g(q)`` if compensated)."""
        full = np.zeros(self.nv)
        full[self.active] = tau
        if self.params.gravity == "compensated":
            full += self.gravity_torque()
        return full

    def energy(self) -> float:
        """Kinetic (links + rotors) plus gravitational potential energy [J] of the real arm.

        In "compensated" and "zero" modes the potential is left out (gravity is cancelled),
        but a payload's in "compensated" (its weight is not).
        """
        M = pin.crba(self.model, self.data, self.q)
        e = 0.5 * float(self.v @ M @ self.v)
        if self.params.gravity == "uncompensated":
            e += float(pin.computePotentialEnergy(self.model, self.data, self.q))
        elif self.payload_model is not None:  # the payload's weight is not compensated
            e += float(pin.computePotentialEnergy(*self.payload_model, self.q))
        return e

    def mass_matrix(self) -> np.ndarray:
        """``M(q)`` including the armature [kg·m²], (nv, nv)."""
        return pin.crba(self.model, self.data, self.q).copy()
