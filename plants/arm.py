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

import dataclasses
import math
from typing import Optional, Sequence, Union

import numpy as np
import pinocchio as pin
from scipy.linalg.lapack import dposv as _dposv

from plants import arm_physics as _kernel
from plants.arm_buffers import (
    ENV_GIVEN,
    ENV_POLE,
    ENV_WALL,
    EP_DAMPING,
    EP_F_GIVEN,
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
    PP_ACTIVE,
    PP_COULOMB,
    PP_LOWER,
    PP_SCALARS,
    PP_UPPER,
    PP_VISCOUS,
    PS_FRICTIONLESS,
    ArmBuffers,
)

from ._validate import check_number
from .robots import (  # noqa: F401 - importable from plants.arm, as before
    DEFAULT_Q0,
    LOCKED_JOINTS,
    TOOL_FRAMES,
    ArmParamError,
    default_tool_frame,
    is_robot_file,
    load_robot,
)

Vector = Union[float, Sequence[float]]

GRAVITY_MODES = ("compensated", "zero", "uncompensated")
MODES = ("joint_space", "base_joint")

def _per_joint(
    name: str, value, n: int, default_major: float, default_minor: float, low: float = 0.0
) -> np.ndarray:
    """Expand a scalar / sequence / None (defaults: joints 1-3 major, others minor) to (n,)."""
    if value is None:
        arr = np.array([default_major if i < 3 else default_minor for i in range(n)], float)
    else:
        try:
            arr = np.array(value, dtype=float)
        except (TypeError, ValueError):
            raise ArmParamError(
                f"{name} must be a number or a list of numbers, got {value!r}"
            ) from None
        if arr.ndim == 0:
            arr = np.full(n, float(arr))
        if arr.shape != (n,):
            raise ArmParamError(f"{name} must have {n} entries (one per joint), got {arr.shape[0]}")
    if not np.all(np.isfinite(arr)) or np.any(arr < low):
        raise ArmParamError(f"{name} = {value!r} is out of range; allowed range [{low:g}, inf)")
    return arr


def _check_scalar(name: str, value, low: float, strict: bool = False) -> float:
    return check_number(name, value, low, strict, ArmParamError)


@dataclasses.dataclass(frozen=True)
class ArmParams:
    """Parameters of :class:`Arm` (SI units, joint quantities in N·m, rad, kg·m²).

    Per-joint fields accept a scalar (all joints), a list (one per joint) or None (the
    documented default of the module docstring).

    Attributes:
        robot: example-robot-data name (``ur5``, ``ur10``, ``panda``, ...) or a URDF / MJCF
            file (:mod:`plants.robots`; a file's friction and armature are its own, zero
            unless given, instead of the defaults below).
        q0: initial configuration [rad] (None: :data:`DEFAULT_Q0` or the robot's ``q0``).
        coulomb: Coulomb friction bound F_c per joint [N·m].
        viscous: viscous friction D per joint [N·m·s/rad].
        gear_ratio: reduction ratio of every joint (armature = ratio² · rotor_inertia).
        rotor_inertia: motor rotor inertia per joint [kg·m²].
        armature: reflected inertia per joint [kg·m²]; overrides gear_ratio/rotor_inertia.
        gravity: ``"compensated"`` | ``"zero"`` | ``"uncompensated"``.
        mode: ``"joint_space"`` (all joints) | ``"base_joint"`` (joint 1 only).
        limit_stiffness: soft joint-limit spring [N·m/rad].
        limit_damping: soft joint-limit damper [N·m·s/rad] (acts only beyond a limit).
        substeps: integration substeps per sample (stiff contacts may need more).
        tool_frame: frame name of the tool point (None: :data:`TOOL_FRAMES`).
        ground: the floor the arm stands on (:func:`plants.task_env.ground_plane`): the tool
            point and the origins of the chain's joints from the third on (a UR's elbow and
            wrist) meet it through the linear penalty law of the plane wall.
        ground_height: the floor's height in the base frame [m].
        ground_stiffness: its stiffness [N/m], > 0.
        ground_damping: its damping [N·s/m], >= 0 (acts only while pressed, only pushing).
        ground_margin: the links' radius around the joint origins [m], >= 0 (the tool
            point, on the flange's face, meets the floor at 0).
        payload: a point mass at the tool point [kg], >= 0, carried by the tool frame's
            parent link: it adds to that link's inertia (pinocchio's ``model.inertias``)
            and so to ``M(q)`` and the Coriolis terms. Its weight is not in the gravity
            compensation, which knows the arm alone (``gravity = "compensated"``: the
            payload's gravity torque acts on the joints; ``"uncompensated"``: the whole
            weight does; ``"zero"``: none).
    """

    robot: str = "ur5"
    q0: Optional[tuple] = None
    coulomb: Optional[Vector] = None
    viscous: Optional[Vector] = None
    gear_ratio: float = 100.0
    rotor_inertia: Optional[Vector] = None
    armature: Optional[Vector] = None
    gravity: str = "compensated"
    mode: str = "joint_space"
    limit_stiffness: float = 2e4
    limit_damping: float = 200.0
    substeps: int = 1
    tool_frame: Optional[str] = None
    ground: bool = True
    ground_height: float = 0.0
    ground_stiffness: float = 2e4
    ground_damping: float = 500.0
    ground_margin: float = 0.05
    payload: float = 0.0

    def __post_init__(self) -> None:
        if not isinstance(self.robot, str) or not self.robot:
            raise ArmParamError(
                f"robot must be an example-robot-data name or a file, got {self.robot!r}"
            )
        if self.gravity not in GRAVITY_MODES:
            raise ArmParamError(f"gravity = {self.gravity!r}; allowed: {', '.join(GRAVITY_MODES)}")
        if self.mode not in MODES:
            raise ArmParamError(f"mode = {self.mode!r}; allowed: {', '.join(MODES)}")
        _check_scalar("gear_ratio", self.gear_ratio, 0.0, strict=True)
        _check_scalar("limit_stiffness", self.limit_stiffness, 0.0)
        _check_scalar("limit_damping", self.limit_damping, 0.0)
        if not isinstance(self.ground, (bool, np.bool_)):
            raise ArmParamError(f"ground = {self.ground!r}; allowed: true or false")
        height = float(self.ground_height) if isinstance(self.ground_height, (int, float)) else None
        if height is None or not math.isfinite(height):
            raise ArmParamError(f"ground_height = {self.ground_height!r} must be a finite number")
        _check_scalar("ground_stiffness", self.ground_stiffness, 0.0, strict=True)
        _check_scalar("ground_damping", self.ground_damping, 0.0)
        _check_scalar("ground_margin", self.ground_margin, 0.0)
        _check_scalar("payload", self.payload, 0.0)
        if (
            isinstance(self.substeps, bool)
            or int(self.substeps) != self.substeps
            or not (1 <= self.substeps <= 100)
        ):
            raise ArmParamError(f"substeps = {self.substeps!r}; allowed: integers in [1, 100]")
        for name in ("coulomb", "viscous", "rotor_inertia", "armature"):
            value = getattr(self, name)
            if value is not None:
                try:
                    arr = np.asarray(value, dtype=float)
                except (TypeError, ValueError):
                    raise ArmParamError(f"{name} must be a number or a list of numbers") from None
                if not np.all(np.isfinite(arr)) or np.any(arr < 0):
                    raise ArmParamError(
                        f"{name} = {value!r} is out of range; allowed range [0, inf)"
                    )
                if arr.ndim == 1:
                    object.__setattr__(self, name, tuple(float(x) for x in arr))
        if self.q0 is not None:
            arr = np.asarray(self.q0, dtype=float)
            if arr.ndim != 1 or not np.all(np.isfinite(arr)):
                raise ArmParamError(f"q0 must be a finite list of joint angles, got {self.q0!r}")
            object.__setattr__(self, "q0", tuple(float(x) for x in arr))


def solve_friction(
    W: np.ndarray,
    u: np.ndarray,
    c: np.ndarray,
    stuck_hint: np.ndarray | None = None,
    sign_hint: np.ndarray | None = None,
    Wu_inv: np.ndarray | None = None,
    A=None,
    max_pivots: int = 8,
    max_sweeps: int = 500,
) -> tuple[np.ndarray, np.ndarray]:
    """Exact implicit Coulomb friction coupled through the inverse inertia ``W``.

    Find the friction impulse ``λ`` and velocity ``v = u − W λ`` with ``|λ_i| ≤ c_i`` and
    ``λ_i = c_i sgn(v_i)`` whenever ``v_i ≠ 0`` (the maximal-dissipation / box-LCP
    conditions; ``W`` symmetric positive definite makes the solution unique). ``u`` is the
    velocity the joints would have without Coulomb friction.

    Method (exact for the active set): guess which joints stick (``S``, ``v_S = 0``) and the
    signs of the sliding ones (``R``, ``λ_R = c_R s_R``); then ``λ_S`` solves the small
    linear system ``W_SS λ_S = u_S − W_SR λ_R`` (Cholesky). The guess is accepted only if every KKT
    condition holds (``|λ_S| ≤ c_S``, ``s_R v_R ≥ 0``); otherwise the violating joints are
    flipped (block principal pivoting). If that does not settle within ``max_pivots``,
    projected Gauss-Seidel sweeps on ``λ`` (convergent for SPD ``W``) produce a new guess,
    which is polished the same way. Stuck joints get exactly ``v_i = 0``.

    Args:
        W: inverse of the (damped) inertia of the moving joints, (n, n).
        u: friction-free velocity, (n,).
        c: impulse bounds ``h F_c`` (≥ 0), (n,).
        stuck_hint, sign_hint: warm start (e.g. the previous step's ``v == 0`` and signs).
        Wu_inv: ``W⁻¹ u`` if known (it is ``h τ`` when the arm starts at rest); used to
            test "everything sticks" without a solve.
        A: unused (kept for callers of the first version).

    Returns:
        ``(v, lam)``.
    """
    n = u.shape[0]
    if Wu_inv is not None and (np.abs(Wu_inv) <= c).all():
        return np.zeros(n), Wu_inv.copy()
    if stuck_hint is None:
        stuck = np.zeros(n, bool)
        sign = np.sign(u)
    else:
        stuck = stuck_hint
        sign = sign_hint
        if not stuck.any() and not sign.all():
            sign = np.where(sign == 0, np.sign(u), sign)
            stuck = sign == 0
    cache = [A]
    for _ in range(max_pivots):
        ok, v, lam, flip_stuck, flip_slide = _polish(W, u, c, stuck, sign, Wu_inv, cache)
        if ok:
            return v, lam
        stuck = (stuck & ~flip_slide) | flip_stuck
        sign = np.where(stuck, 0.0, np.where(flip_slide, np.sign(lam), sign))
    # Projected Gauss-Seidel on λ (dual coordinate descent), then polish its active set.
    lam = np.zeros(n)
    v = u.copy()
    diag = np.diag(W).copy()
    for sweep in range(max_sweeps):
        for i in range(n):
            new = min(max(lam[i] + v[i] / diag[i], -c[i]), c[i])
            d = new - lam[i]
            if d != 0.0:
                v -= W[:, i] * d
                lam[i] = new
        if sweep % 5 == 4:
            stuck = np.abs(lam) < c * (1.0 - 1e-12)
            sign = np.where(stuck, 0.0, np.sign(lam))
            ok, v2, lam2, _, _ = _polish(W, u, c, stuck, sign, Wu_inv, cache)
            if ok:
                return v2, lam2
    return v, lam


def _polish(W, u, c, stuck, sign, Wu_inv, cache):
    """Solve the linear system of one active-set guess and check its KKT conditions.

    With ``λ_R = c_R s_R`` and ``r = u − W_{:,R} λ_R``, the stuck joints need
    ``W_SS λ_S = r_S`` (Cholesky, LAPACK ``dposv``); then ``v = r − W_{:,S} λ_S``.
    """
    n = u.shape[0]
    lam = c * sign
    n_stuck = int(np.count_nonzero(stuck))
    if n_stuck == 0:
        v = u - W @ lam
    elif n_stuck == n:
        lam = Wu_inv.copy() if Wu_inv is not None else np.linalg.solve(W, u)
        v = np.zeros(n)
    else:
        S = np.flatnonzero(stuck)
        r = u - W @ lam
        if n_stuck == 1:
            i = S[0]
            lam_i = r[i] / W[i, i]
            v = r - W[:, i] * lam_i
            lam[i] = lam_i
        else:
            _, lam_S, info = _dposv(W[S][:, S], r[S])
            if info != 0:  # not positive definite numerically: fall back to LU
                lam_S = np.linalg.solve(W[S][:, S], r[S])
            v = r - W[:, S] @ lam_S
            lam[S] = lam_S
        v[S] = 0.0
    slide_ok = (sign * v > 0.0) | stuck
    hold_ok = np.abs(lam) <= c  # sliding joints have |λ| = c exactly
    if slide_ok.all() and hold_ok.all():
        return True, v, lam, None, None
    return False, v, lam, ~slide_ok, ~hold_ok  # flips: slide -> stick, stick -> slide


_ZERO3 = np.zeros(3)
_ZERO3.setflags(write=False)
_UNSET = object()

#: Implementations of the per-sample arithmetic: the numba kernels of plants.arm_physics,
#: or the numpy reference path (used when numba is not importable).
BACKENDS = ("numba", "numpy")
DEFAULT_BACKEND = "numba" if _kernel.AVAILABLE else "numpy"
#: Seconds the first Arm spent compiling / loading the kernels (None: not yet).
WARM_UP_SECONDS: float | None = None


def _warm_up() -> None:
    """Compile (or load from numba's on-disk cache) the kernels once per process."""
    global WARM_UP_SECONDS
    if WARM_UP_SECONDS is None:
        WARM_UP_SECONDS = _kernel.warm_up()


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


class Arm:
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
            from plants.hand import SpringHand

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
        if self.compiled:
            _warm_up()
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
    @property
    def q(self) -> np.ndarray:
        """Configuration [rad], (nv,) (a copy)."""
        return self.buffers.X[0].copy()

    @q.setter
    def q(self, value) -> None:
        X = self.buffers.X.copy()
        X[0] = value
        self.buffers.X, self.buffers.status = X, None

    @property
    def v(self) -> np.ndarray:
        """Joint velocities [rad/s], (nv,) (a copy)."""
        return self.buffers.X[1].copy()

    @v.setter
    def v(self, value) -> None:
        X = self.buffers.X.copy()
        X[1] = value
        self.buffers.X, self.buffers.status = X, None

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
        from plants.task_env import ground_plane

        pr = self.params
        self.ground = (ground_plane(pr.ground_height, pr.ground_stiffness, pr.ground_damping)
                       if on else None)
        self.buffers.ep_key = (_UNSET, _UNSET)  # rebuild EP at the next sample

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

    def set_hand(self, stiffness: float, damping: float, max_force: float) -> None:
        """Change the hand's spring-damper live (validated ``HandParams``); next sample on."""
        from plants.hand import HandParams

        self.hand.params = HandParams(stiffness, damping, max_force)

    # -- observation -------------------------------------------------------------------------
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

    def set_coulomb(self, coulomb) -> None:
        """Change the Coulomb bounds F_c per joint [N·m] from the next step (``params`` keeps
        the original): lets a caller drive a velocity-dependent law such as Stribeck's
        (:mod:`app.logs.record`)."""
        self.coulomb = _per_joint("coulomb", coulomb, self.nv, 0.0, 0.0)
        self._c = self._h * self.coulomb[self.active]
        self._frictionless = not self._c.any()
        self.buffers.PP[0, : self.dof] = self._c
        self.buffers.PP[5, 4] = float(self._frictionless)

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
