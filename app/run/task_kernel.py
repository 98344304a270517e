"""The compiled task-space sample: Cartesian virtual object, damped-least-squares IK, servos.

The compiled copy of :class:`controllers.CartesianAdmittance` and of
:class:`app.run.task_ik.DifferentialIK`, with the per-joint servo (36)/(7) of the joint-space
lanes (:func:`app.run.joint_servo_kernel.servo_joint`, the laws of
:mod:`app.run.control_laws_jit`, bit-equal to :mod:`controllers`), for the
task-space lanes of :mod:`app.run.task_space` (tests hold both paths equal). After
pinocchio's ``crba`` + ``nonLinearEffects`` one call does the whole closed-loop sample:
:func:`task_lane_sample` on the lane's three buffers (what the lanes run: the servo's
``C``, the object's and the IK's ``T`` of :func:`task_layout`, the arm's ``A`` of
:func:`app.run.joint_servo_kernel.arm_layout`), or :func:`task_lane_step` on the same arrays passed
one by one (tested equal, bit for bit):

1. the virtual object (40) per axis on the sensor force ``f`` and the torque
   ``n = (R_d r) × f`` of a grasp offset ``r`` fixed to the object;
2. one IK step from ``q_d(k−1)`` to the object's pose; if the result misses the pose by
   more than the hold tolerances, the object is held at the reached pose (as near the
   target as the tolerances allow: :func:`app.run.task_ik.hold_pose`), with the velocity
   the arm achieved;
3. the six servos on ``q_d(k)``, unchanged (the joint-space lanes' coefficient rows ``CP``
   and state ``CS``; ``v_d`` there is left unused);
4. the arm's dynamics and observation (:mod:`plants.arm_physics`).

The smallest singular value that sets the damping is that of ``J`` at ``q_d(k−1)``,
estimated by inverse iteration on ``J Jᵀ`` warm-started from the previous sample's
vector (converged to 1e-10 relative, a few iterations per sample; the reference uses an
SVD). No SVD is needed per sample.

Layouts (float64, C order; n joints):

``TP`` (24,) parameters and ``TS`` (30,) state: their slots are named in
:mod:`app.run.kernel_buffers`.
``JL`` (3, n): lower and upper position limits [rad], largest step ``v_max T`` [rad].
``QD`` (n,) ``q_d``; ``PQ`` (12,) its tool pose (x, R row major); ``JQ`` (6, n) its Jacobian.
"""

from __future__ import annotations

import math
import sys
import time

import numpy as np

import app.run.control_laws_jit
import app.run.joint_servo_kernel
import app.run.kernel_buffers
import plants.arm_buffers
import plants.arm_friction_kernel
import plants.arm_kinematics
import plants.arm_physics
from app.run import joint_servo_kernel, so3_kernel
from app.run.control_laws_jit import virtual_object_velocity
from app.run.joint_servo_kernel import AVAILABLE, N_CP, N_CS, arm_views, servo_joint
from app.run.kernel_buffers import (
    CP_D,
    CP_F_SAT,
    CP_T,
    CS_PD1,
    CS_V_D,
    N_TP,
    N_TS,
    TP_C_A,
    TP_C_B,
    TP_EPS,
    TP_GRASP,
    TP_HOLD_ROTATION,
    TP_HOLD_TRANSLATION,
    TP_LAMBDA_MAX,
    TP_MAX_ROTATION,
    TP_MAX_TRANSLATION,
    TP_T,
    TS_HELD,
    TS_IK_VECTOR,
    TS_LAMBDA,
    TS_N_LIMITED,
    TS_R_D,
    TS_RESIDUAL,
    TS_SCALED,
    TS_SIGMA_MIN,
    TS_V_D,
    TS_W_D,
    TS_X_D,
)
from app.run.so3_kernel import _rot_error, exp3_into, log3_into  # noqa: F401 - as before
from plants import numba_cache
from plants.arm_buffers import (
    EP_HAND_ON,
    N_EP,
    N_PP,
    PP_ACTIVE,
    PP_LOWER,
    PP_SCALARS,
    PP_UPPER,
    PS_H,
)
from plants.arm_physics import (
    chain_fk,
    chol_solve_into,
    cholesky_into,
    dynamics_into,
    dynamics_ws,
    njit,
    observe_fk,
    tool_from_fk,
)

# ---------------------------------------------------------------------------------------
# kinematics: tool pose and its 6-row LOCAL_WORLD_ALIGNED Jacobian
# ---------------------------------------------------------------------------------------


@njit(cache=True)
def pose_jacobian(KIN, FP, q, x, R, J6):
    """Forward kinematics on the chain of :func:`plants.arm_physics.kinematic_chain`: the
    tool point ``x``, rotation ``R`` and ``J6`` (6, nv): rows 0-2 ``ω_i × (x − p_i)``, rows
    3-5 ``ω_i`` (pinocchio's ``LOCAL_WORLD_ALIGNED``)."""
    nc = KIN.shape[0]
    oR = np.empty((nc, 3, 3))
    op = np.empty((nc, 3))
    chain_fk(KIN, q, oR, op)
    tool_from_fk(KIN, FP, oR, op, J6[:3], x)  # x and the translational rows 0-2
    last = nc - 1
    for a in range(3):
        for b in range(3):
            R[a, b] = (oR[last, a, 0] * FP[b] + oR[last, a, 1] * FP[3 + b]
                       + oR[last, a, 2] * FP[6 + b])
    for i in range(J6.shape[1]):
        for a in range(3, 6):
            J6[a, i] = 0.0
    for c in range(nc):  # rotational rows 3-5: the joint axes ω_i
        i = int(KIN[c, 1])
        for a in range(3):
            J6[3 + a, i] = (oR[c, a, 0] * KIN[c, 15] + oR[c, a, 1] * KIN[c, 16]
                            + oR[c, a, 2] * KIN[c, 17])


# ---------------------------------------------------------------------------------------
# damped least squares
# ---------------------------------------------------------------------------------------


@njit(cache=True)
def _sigma_min(A, u, n_free):
    """Smallest singular value of ``J`` from ``A = J Jᵀ`` (6, 6): 0 with fewer than 6 free
    joints, else inverse iteration on ``A`` from the unit vector ``u`` (updated in place)."""
    if n_free < 6:
        return 0.0
    tr = 0.0
    for i in range(6):
        tr += A[i, i]
    shift = 1e-12 * tr
    As = A.copy()
    for i in range(6):
        As[i, i] += shift
    L = np.empty((6, 6))
    if not cholesky_into(As, L):
        return 0.0
    nu = 0.0
    for i in range(6):
        nu += u[i] * u[i]
    if not nu > 0.0:
        for i in range(6):
            u[i] = 1.0 / math.sqrt(6.0)
    y = np.empty(6)
    Au = np.empty(6)
    rq_old = -1.0
    rq = 0.0
    for _ in range(60):
        chol_solve_into(L, u, y)
        ny = 0.0
        for i in range(6):
            ny += y[i] * y[i]
        ny = math.sqrt(ny)
        for i in range(6):
            u[i] = y[i] / ny
        rq = 0.0  # Rayleigh quotient uᵀ A u
        for i in range(6):
            s = 0.0
            for k in range(6):
                s += A[i, k] * u[k]
            Au[i] = s
            rq += u[i] * s
        if abs(rq - rq_old) <= 1e-10 * (abs(rq) + 1e-300):
            break
        rq_old = rq
    return math.sqrt(max(rq, 0.0))


@njit(cache=True)
def dls_into(J6, e, free, lam_max, eps, u, dq, info):
    """``dq[free] = J_freeᵀ (J_free J_freeᵀ + λ² I)⁻¹ e`` (zero elsewhere); ``info[0] = λ``,
    ``info[1] = σ_min`` (that of J_free; 0 if fewer than 6 joints are free)."""
    nv = J6.shape[1]
    A = np.zeros((6, 6))
    n_free = 0
    for i in range(nv):
        if free[i]:
            n_free += 1
            for a in range(6):
                ja = J6[a, i]
                for b in range(a + 1):
                    A[a, b] += ja * J6[b, i]
    for a in range(6):
        for b in range(a):
            A[b, a] = A[a, b]
    smin = _sigma_min(A, u, n_free)
    lam2 = 0.0
    if smin < eps:
        r = smin / eps
        lam2 = lam_max * lam_max * (1.0 - r * r)
    for a in range(6):
        A[a, a] += lam2
    L = np.empty((6, 6))
    y = np.zeros(6)
    if cholesky_into(A, L):
        chol_solve_into(L, e, y)
    for i in range(nv):
        s = 0.0
        if free[i]:
            for a in range(6):
                s += J6[a, i] * y[a]
        dq[i] = s
    info[0] = math.sqrt(lam2)
    info[1] = smin


@njit(cache=True)
def ik_step(KIN, FP, TP, JL, TS, QD, PQ, JQ, xt, Rt):
    """One damped-least-squares step from ``QD`` (pose ``PQ``, Jacobian ``JQ``) toward
    ``(xt, Rt)`` (:class:`app.run.task_ik.DifferentialIK.step`); ``QD``, ``PQ``, ``JQ`` are
    updated to the new ``q_d``. Returns True if the new pose is within the hold tolerances."""
    nv = QD.shape[0]
    R = PQ[3:].reshape(3, 3)
    e = np.empty(6)
    for a in range(3):
        e[a] = xt[a] - PQ[a]
    w = np.empty(3)
    _rot_error(Rt, R, w)
    e[3], e[4], e[5] = w[0], w[1], w[2]
    nt = math.sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2])
    nr = math.sqrt(e[3] * e[3] + e[4] * e[4] + e[5] * e[5])
    sc = 1.0
    if nt > 0.0:
        sc = min(sc, TP[TP_MAX_TRANSLATION] / nt)
    if nr > 0.0:
        sc = min(sc, TP[TP_MAX_ROTATION] / nr)
    if sc < 1.0:
        for a in range(6):
            e[a] *= sc
    free = np.ones(nv, np.bool_)
    dq = np.zeros(nv)
    sol = np.zeros(nv)
    lo = np.empty(nv)
    hi = np.empty(nv)
    for i in range(nv):
        lo[i] = min(JL[0, i] - QD[i], 0.0)
        hi[i] = max(JL[1, i] - QD[i], 0.0)
    u = TS[TS_IK_VECTOR : TS_IK_VECTOR + 6]
    info = np.empty(2)
    rest = np.empty(6)
    n_lim = 0
    for _ in range(nv):
        for a in range(6):
            s = e[a]
            for i in range(nv):
                if not free[i]:
                    s -= JQ[a, i] * dq[i]
            rest[a] = s
        dls_into(JQ, rest, free, TP[TP_LAMBDA_MAX], TP[TP_EPS], u, sol, info)
        over = False
        for i in range(nv):
            if free[i]:
                dq[i] = sol[i]
                if dq[i] < lo[i] or dq[i] > hi[i]:
                    over = True
        if not over:
            break
        for i in range(nv):
            if free[i] and (dq[i] < lo[i] or dq[i] > hi[i]):
                dq[i] = min(max(dq[i], lo[i]), hi[i])
                free[i] = False
                n_lim += 1
        if n_lim == nv:
            break
    scale = 0.0
    for i in range(nv):
        scale = max(scale, abs(dq[i]) / JL[2, i])
    scaled = scale > 1.0
    for i in range(nv):
        if scaled:
            dq[i] = dq[i] / scale
        QD[i] += dq[i]
    x = PQ[:3]
    pose_jacobian(KIN, FP, QD, x, R, JQ)
    r2 = 0.0
    for a in range(3):
        d = xt[a] - x[a]
        r2 += d * d
    _rot_error(Rt, R, w)
    rr2 = w[0] * w[0] + w[1] * w[1] + w[2] * w[2]
    TS[TS_SCALED] = 1.0 if scaled else 0.0
    TS[TS_LAMBDA], TS[TS_SIGMA_MIN], TS[TS_N_LIMITED] = info[0], info[1], n_lim
    TS[TS_RESIDUAL] = math.sqrt(r2 + rr2)
    return math.sqrt(r2) <= TP[TP_HOLD_TRANSLATION] and math.sqrt(rr2) <= TP[TP_HOLD_ROTATION]


# ---------------------------------------------------------------------------------------
# the virtual object and the servos
# ---------------------------------------------------------------------------------------


@njit(cache=True)
def object_step(TP, TS, f, wd):
    """:meth:`controllers.CartesianAdmittance.step` on ``TS`` with force ``f`` and the
    torque ``(R_d r) × f`` of the grasp offset ``r``; ``wd`` (6,) the desired wrench."""
    R = TS[TS_R_D : TS_R_D + 9].reshape(3, 3)
    r0 = R[0, 0] * TP[TP_GRASP] + R[0, 1] * TP[TP_GRASP + 1] + R[0, 2] * TP[TP_GRASP + 2]
    r1 = R[1, 0] * TP[TP_GRASP] + R[1, 1] * TP[TP_GRASP + 1] + R[1, 2] * TP[TP_GRASP + 2]
    r2 = R[2, 0] * TP[TP_GRASP] + R[2, 1] * TP[TP_GRASP + 1] + R[2, 2] * TP[TP_GRASP + 2]
    u = np.empty(6)
    u[0], u[1], u[2] = f[0], f[1], f[2]
    u[3] = r1 * f[2] - r2 * f[1]
    u[4] = r2 * f[0] - r0 * f[2]
    u[5] = r0 * f[1] - r1 * f[0]
    T = TP[TP_T]
    for a in range(6):
        TS[TS_V_D + a] = virtual_object_velocity(TP[TP_C_A + a], TP[TP_C_B + a], TS[TS_V_D + a],
                                                 u[a], wd[a])  # (40a)
    for a in range(3):
        TS[TS_X_D + a] += T * TS[TS_V_D + a]  # (40b)
    E = np.empty((3, 3))
    exp3_into(T * TS[TS_W_D], T * TS[TS_W_D + 1], T * TS[TS_W_D + 2], E)
    Rn = np.empty((3, 3))
    for a in range(3):
        for b in range(3):
            Rn[a, b] = E[a, 0] * R[0, b] + E[a, 1] * R[1, b] + E[a, 2] * R[2, b]
    for a in range(3):
        for b in range(3):
            R[a, b] = Rn[a, b]


@njit(cache=True)
def servo_into(CP, CS, p, p_d, out, sat):
    """(36)/(7) for every joint on a given ``p_d`` (:func:`app.run.joint_servo_kernel.control_into`
    without its virtual object); ``out`` rows p, p_d, τ, (3, 4 left), σ, τ*."""
    n = p.shape[0]
    for j in range(n):
        CS[CS_V_D, j] = (p_d[j] - CS[CS_PD1, j]) / CP[CP_T, j]  # q̇_d, for the record
        tau, sigma, tau_star = servo_joint(CP, CS, j, p_d[j], p_d[j] - p[j])
        out[0, j] = p[j]
        out[1, j] = p_d[j]
        out[2, j] = tau
        out[5, j] = sigma
        out[6, j] = tau_star
        sat[j] = abs(tau) >= CP[CP_F_SAT, j]


@njit(cache=True)
def task_control(CP, CS, TP, JL, TS, QD, PQ, JQ, KIN, FP, p, f_joint, f, wd, out, sat):
    """Steps 1-3 of the module docstring: object, IK (with the hold), servos. ``f`` (3,) is
    the sensor force, ``f_joint`` its ``Jᵀ f`` (recorded as the lanes' ``f``)."""
    nv = QD.shape[0]
    q_prev = QD.copy()
    x_prev = PQ[:3].copy()
    R_prev = PQ[3:].reshape(3, 3).copy()
    object_step(TP, TS, f, wd)
    xt = TS[TS_X_D : TS_X_D + 3].copy()
    Rt = TS[TS_R_D : TS_R_D + 9].reshape(3, 3).copy()
    ok = ik_step(KIN, FP, TP, JL, TS, QD, PQ, JQ, xt, Rt)
    TS[TS_HELD] = 0.0 if ok else 1.0
    if not ok:  # hold the object at the reached pose, with the velocity achieved
        T = TP[TP_T]
        w = np.empty(3)
        R = PQ[3:].reshape(3, 3)
        _rot_error(R, R_prev, w)
        for a in range(3):
            TS[TS_V_D + a] = (PQ[a] - x_prev[a]) / T
            TS[TS_W_D + a] = w[a] / T
        # as near the target as the tolerances allow (app.run.task_ik.hold_pose); a part
        # within its tolerance stays as object_step left it (TS holds xt, Rt)
        et = np.empty(3)
        for a in range(3):
            et[a] = xt[a] - PQ[a]
        n_t = math.sqrt(et[0] * et[0] + et[1] * et[1] + et[2] * et[2])
        if n_t > TP[TP_HOLD_TRANSLATION]:
            s_t = TP[TP_HOLD_TRANSLATION] / n_t
            for a in range(3):
                TS[TS_X_D + a] = PQ[a] + et[a] * s_t
        _rot_error(Rt, R, w)
        n_r = math.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
        if n_r > TP[TP_HOLD_ROTATION]:
            s_r = TP[TP_HOLD_ROTATION] / n_r
            E = np.empty((3, 3))
            exp3_into(w[0] * s_r, w[1] * s_r, w[2] * s_r, E)
            for a in range(3):
                for b in range(3):
                    TS[TS_R_D + 3 * a + b] = (E[a, 0] * R[0, b] + E[a, 1] * R[1, b]
                                         + E[a, 2] * R[2, b])
    servo_into(CP, CS, p, QD, out, sat)
    for j in range(nv):
        out[3, j] = f_joint[j]
        s = 0.0
        for a in range(6):
            s += JQ[a, j] * wd[a]
        out[4, j] = s
    return q_prev


@njit(cache=True)
def task_lane_step(CP, CS, TP, JL, TS, QD, PQ, JQ, wd, out, sat, PP, X, Xn, M, nle, JF, OB,
                   KIN, FP, target, EP, OBn, JFn, J):
    """The whole task-space sample (module docstring): control on the observation ``OB``,
    ``JF`` of sample k, then the arm's step and its observation at k+1 into ``OBn``, ``JFn``,
    ``J``. Returns the dynamics status."""
    nv = X.shape[1]
    act = PP[PP_ACTIVE, :nv].astype(np.int64)
    p = X[0].copy()
    f = OB[5].copy()
    fj = JF[1, :nv].copy()
    task_control(CP, CS, TP, JL, TS, QD, PQ, JQ, KIN, FP, p, fj, f, wd, out, sat)
    tau = out[2].copy()
    status = dynamics_into(PP, act, X, Xn, M, nle, tau, JF[0])
    observe_fk(KIN, FP, Xn, J, target, EP[EP_HAND_ON] != 0.0, EP, act, OBn, JFn, True)
    return status


def task_layout(nv: int) -> dict[str, tuple[int, tuple[int, ...]]]:
    """``{section: (offset, shape)}`` of a task lane's buffer ``T`` (same arithmetic as
    :func:`task_views`): TP, TS, PQ, QD, JL, JQ and the desired wrench WD; ``"size"`` its
    length."""
    shapes = {"TP": (N_TP,), "TS": (N_TS,), "PQ": (12,), "QD": (nv,), "JL": (3, nv),
              "JQ": (6, nv), "WD": (6,)}
    out, o = {}, 1
    for name in TASK_SECTIONS:
        out[name] = (o, shapes[name])
        o += int(np.prod(shapes[name]))
    out["size"] = (o, ())
    return out


TASK_SECTIONS = ("TP", "TS", "PQ", "QD", "JL", "JQ", "WD")


@njit(inline="always")
def task_views(T):
    """The sections of a task lane's buffer ``T`` (:func:`task_layout`; ``T[0]`` is nv)."""
    nv = int(T[0])
    o = 1
    TP = T[o : o + N_TP]
    o += N_TP
    TS = T[o : o + N_TS]
    o += N_TS
    PQ = T[o : o + 12]
    o += 12
    QD = T[o : o + nv]
    o += nv
    JL = T[o : o + 3 * nv].reshape(3, nv)
    o += 3 * nv
    JQ = T[o : o + 6 * nv].reshape(6, nv)
    o += 6 * nv
    WD = T[o : o + 6]
    return TP, TS, PQ, QD, JL, JQ, WD


@njit(cache=True)
def task_lane_sample(C, T, A, M, nle, target, has_target, out):
    """:func:`task_lane_step` on one lane's three buffers, in place (as
    :func:`app.run.joint_servo_kernel.lane_sample` for the joint-space lanes): ``C`` the servo's
    (CP, CS), ``T`` the object's and the IK's (:func:`task_layout`), ``A`` the arm's
    (:func:`app.run.joint_servo_kernel.arm_layout`). The new state goes to ``A``'s scratch, then
    over ``X``; ``JF``, ``OB`` and ``J`` are overwritten after the control has read them.
    ``out`` (8, n): rows p, q_d, τ, Jᵀf, Jᵀw_d, σ, τ*, then the saturation flags as
    1.0 / 0.0. Returns the dynamics status."""
    PP, X, Xn, JF, J, EP, OB, KIN, FP, WS = arm_views(A)
    TP, TS, PQ, QD, JL, JQ, WD = task_views(T)
    CP = C[:N_CP]
    CS = C[N_CP : N_CP + N_CS]
    nv = X.shape[1]
    act = PP[PP_ACTIVE, :nv].astype(np.int64)
    p = X[0].copy()
    f = OB[5].copy()
    fj = JF[1, :nv].copy()
    task_control(CP, CS, TP, JL, TS, QD, PQ, JQ, KIN, FP, p, fj, f, WD, out, out[7])
    tau = out[2].copy()
    status = dynamics_ws(PP, act, X, Xn, M, nle, tau, JF[0], WS[2 * nv + nv :])
    observe_fk(KIN, FP, Xn, J, target, has_target, EP, act, OB, JF, True)
    X[:, :] = Xn
    return status


# numba's cache checks only this file; task_lane_step compiles plants.arm_physics's kernels in
# (and the friction and kinematics kernels they call).
# The buffers' named indices (plants.arm_buffers) are compiled in as constants.
numba_cache.depends_on(numba_cache.kernels_of(sys.modules[__name__]), plants.arm_physics,
                        plants.arm_friction_kernel, plants.arm_kinematics, so3_kernel,
                        app.run.joint_servo_kernel, app.run.control_laws_jit, plants.arm_buffers,
                        app.run.kernel_buffers)


#: Rough CPU seconds to compile these kernels on a cold cache (app/run/warm.py).
WARM_UP_COLD_S = 13.0


def warm_up() -> float:
    """Compile (or load from numba's cache) these kernels with the lanes' argument types."""
    t0 = time.perf_counter()
    if not AVAILABLE:
        return 0.0
    joint_servo_kernel.warm_up()
    nv = 6
    KIN = np.zeros((nv, 18))
    KIN[:, 0] = np.arange(nv) - 1
    KIN[:, 1] = np.arange(nv)
    KIN[:, 2] = np.arange(nv) % 3
    KIN[:, 3:12] = np.eye(3).reshape(9)
    KIN[:, 12] = 0.1
    for c in range(nv):
        KIN[c, 15 + c % 3] = 1.0
    FP = np.zeros(12)
    FP[:9] = np.eye(3).reshape(9)
    TP = np.zeros(N_TP)
    TP[TP_C_A : TP_C_B + 6] = 1.0
    TP[TP_T : TP_HOLD_ROTATION + 1] = 1e-3, 0.1, 0.1, 1.0, 1.0
    TP[TP_MAX_TRANSLATION : TP_MAX_ROTATION + 1] = 0.01, 0.05
    JL = np.zeros((3, nv))
    JL[0], JL[1], JL[2] = -1.0, 1.0, 1.0
    TS = np.zeros(N_TS)
    TS[TS_R_D : TS_R_D + 9] = np.eye(3).reshape(9)
    QD = np.full(nv, 0.3)
    PQ = np.zeros(12)
    JQ = np.zeros((6, nv))
    pose_jacobian(KIN, FP, QD, PQ[:3], PQ[3:].reshape(3, 3), JQ)
    CP = np.zeros((joint_servo_kernel.N_CP, nv))
    CP[CP_T] = 1e-3
    CP[CP_D] = 1.0  # (36e)'s denominator, > 0 as validated gains make it
    CS = np.zeros((joint_servo_kernel.N_CS, nv))
    out = np.empty((7, nv))
    sat = np.empty(nv, np.bool_)
    PP = np.zeros((N_PP, 8))
    PP[PP_LOWER, :nv], PP[PP_UPPER, :nv] = -1.0, 1.0
    PP[PP_ACTIVE, :nv] = np.arange(nv)
    PP[PP_SCALARS, PS_H] = 1e-3
    X = np.zeros((4, nv))
    X[0] = QD
    task_lane_step(CP, CS, TP, JL, TS, QD, PQ, JQ, np.zeros(6), out, sat, PP, X,
                   np.empty_like(X), np.eye(nv), np.zeros(nv), np.zeros((2, nv)),
                   np.zeros((6, 3)), KIN, FP, np.zeros(3), np.zeros(N_EP), np.empty((6, 3)),
                   np.empty((2, nv)), np.empty((3, nv)))
    task_control(CP, CS, TP, JL, TS, QD, PQ, JQ, KIN, FP, X[0].copy(), np.zeros(nv),
                 np.zeros(3), np.zeros(6), out, sat)
    # the packed form the lanes run: buffers as TaskSpaceLane builds them
    lay = joint_servo_kernel.arm_layout(nv, nv, nv, N_EP)
    A = np.zeros(lay["size"][0])
    A[: joint_servo_kernel.N_HEAD] = nv, nv, nv, N_EP
    for name, arr in (("PP", PP), ("X", X), ("KIN", KIN), ("FP", FP)):
        o, shape = lay[name]
        A[o : o + arr.size] = arr.reshape(-1)
    tl = task_layout(nv)
    T = np.zeros(tl["size"][0])
    T[0] = nv
    for name, arr in (("TP", TP), ("TS", TS), ("PQ", PQ), ("QD", QD), ("JL", JL), ("JQ", JQ)):
        o, shape = tl[name]
        T[o : o + arr.size] = arr.reshape(-1)
    C = np.zeros((joint_servo_kernel.N_C, nv))
    C[: joint_servo_kernel.N_CP] = CP
    task_lane_sample(C, T, A, np.eye(nv), np.zeros(nv), np.zeros(3), False, np.empty((8, nv)))
    return time.perf_counter() - t0


__all__ = ["N_TP", "N_TS", "exp3_into", "ik_step", "log3_into", "object_step",
           "pose_jacobian", "servo_into", "task_control", "task_lane_sample", "task_lane_step",
           "task_layout", "task_views", "warm_up"]
