"""The compiled closed-loop arm sample: admittance (40) + servo (36)/(7), then the arm's physics.

The control laws live in :mod:`controllers`; the arm's lanes run their compiled form, the
helpers of :mod:`app.run.control_laws_jit`, per joint on the servo's own coefficients and state
(:class:`app.run.joint_control.JointControl` copies them in from ``servo.coefficient_arrays``
and the admittance's; tests pin τ, σ and the state to :mod:`controllers` to the bit).
The physics kernels it calls (:func:`plants.arm_physics.dynamics_into`,
:func:`plants.arm_physics.observe_fk`) stay in :mod:`plants`, which knows no controller.

* :func:`servo_joint` - the servo (36) (PSMC2 family) or (7) (SPID) for one joint, its state
  aged in ``CS`` (also the task-space kernel's servo): :func:`servo_command` ((36a)-(36d)),
  then :func:`servo_commit` ((36e) and the state's lags), which the transpose-Jacobian lanes
  call apart, for every joint, as :func:`servo_command_into` and :func:`servo_commit_into`;
* :func:`control_into` - the virtual object (40) and :func:`servo_joint` for all joints;
* :func:`lane_step` - :func:`control_into` then :func:`plants.arm_physics.dynamics_into`;
* :func:`lane_step_fk` - :func:`lane_step` then :func:`plants.arm_physics.observe_fk`: the whole
  closed-loop sample in one call;
* :func:`lane_sample` - :func:`lane_step_fk` on a lane's two preallocated buffers, updated in
  place (what :class:`app.run.arm_lanes.ArmLane` calls once per sample: few arguments, so the
  call's dispatch stays small next to the physics).

``CP`` (23, n) servo + admittance coefficients, ``CS`` (8, n) their state (rows named in
:mod:`app.run.kernel_buffers`). Other layouts: :mod:`plants.arm_physics`, :mod:`plants.arm_buffers`.

A lane's buffers for :func:`lane_sample`:

* ``C`` (32, n): ``CP``, then ``CS``, then the desired force ``f_d`` (one row);
* ``A`` (1-D): a header of :data:`N_HEAD` numbers (``nv``, ``n``, the chain's rows ``nc``, the
  length of ``EP``), then the plant's arrays one after the other: ``PP`` (6, max(nv, 8)),
  ``X`` (4, nv), a scratch ``X`` for the new state, ``JF`` (2, nv), ``J`` (3, nv), ``EP``,
  ``OB`` (6, 3), ``KIN`` (nc, 18), ``FP`` (12,), and the work array of :func:`lane_step_ws`
  (:func:`arm_layout`; numba reads the same offsets in :func:`arm_views`).
"""

from __future__ import annotations

import sys
import time

import numpy as np

import app.run.control_laws_jit
import app.run.kernel_buffers
import plants.arm_buffers
import plants.arm_friction_kernel
import plants.arm_kinematics
import plants.arm_physics
from app.run.control_laws_jit import psmc2_command, psmc2_proxy, spid_step, virtual_object_limited
from app.run.kernel_buffers import (
    CP_B,
    CP_B_T,
    CP_C1,
    CP_C2,
    CP_C3,
    CP_C_A,
    CP_C_B,
    CP_CS,
    CP_D,
    CP_E1,
    CP_F,
    CP_F_SAT,
    CP_H_T,
    CP_J_T2,
    CP_K,
    CP_L,
    CP_M_T2,
    CP_P_MAX,
    CP_P_MIN,
    CP_SPID,
    CP_T,
    CP_T2,
    CP_V_MAX,
    CS_A1,
    CS_A2,
    CS_A3,
    CS_E1,
    CS_E2,
    CS_I,
    CS_PD1,
    CS_PD2,
    CS_V_D,
    N_C,
    N_CP,
    N_CS,
)
from plants import numba_cache
from plants.arm_buffers import (
    EP_HAND_ON,
    N_EP,
    PP_ACTIVE,
    dummy_plant_buffers,
)
from plants.arm_physics import AVAILABLE, dynamics_ws, dynamics_ws_size, njit, observe_fk
from plants.arm_physics import warm_up as _warm_up_plant

N_HEAD = 4  # header of a lane's plant buffer A: nv, n, nc, len(EP)
#: The sections of A after its header, in order, and their shapes.
ARM_SECTIONS = ("PP", "X", "Xn", "JF", "J", "EP", "OB", "KIN", "FP", "WS")


def arm_layout(nv: int, n: int, nc: int, n_ep: int) -> dict[str, tuple[int, tuple[int, ...]]]:
    """``{section: (offset, shape)}`` of a lane's plant buffer ``A`` (same arithmetic as
    :func:`arm_views`); ``"size"`` holds the buffer's length."""
    shapes = {"PP": (6, max(nv, 8)), "X": (4, nv), "Xn": (4, nv), "JF": (2, nv),
              "EP": (n_ep,), "OB": (6, 3), "J": (3, nv), "KIN": (nc, 18), "FP": (12,),
              "WS": (2 * n + nv + dynamics_ws_size(nv, n),)}  # lane_step_ws's work array
    out, o = {}, N_HEAD
    for name in ARM_SECTIONS:
        shape = shapes[name]
        out[name] = (o, shape)
        o += int(np.prod(shape))
    out["size"] = (o, ())
    return out


@njit(inline="always", error_model="numpy")  # part of its callers' code only
def servo_command(CP, CS, j, p_d, e):
    """(36a)-(36d) (the PSMC2 family) or (7) (SPID, where ``CP[CP_SPID, j]`` is set) for joint
    ``j`` on ``p_d(k)`` and ``e(k) = p_d(k) − p(k)``, by the helpers of
    :mod:`app.run.control_laws_jit` on the joint's coefficients and state, which it leaves as
    they are. Returns ``(τ, σ, τ*, carry)``: ``carry`` is what :func:`servo_commit` needs,
    (36a)'s ``τ_f`` (SPID: the new integral ``I(k)``; ``σ = e``, as :class:`controllers.SPID`
    reports)."""
    if CP[CP_SPID, j] != 0.0:
        tau, integral, tau_star = spid_step(
            CP[CP_M_T2, j], CP[CP_B_T, j], CP[CP_K, j], CP[CP_L, j], CP[CP_F, j], CP[CP_T, j],
            CS[CS_PD1, j], CS[CS_PD2, j], CS[CS_E1, j], CS[CS_I, j], p_d, e)
        return tau, e, tau_star, integral
    return psmc2_command(
        CP[CP_CS, j], CP[CP_C1, j], CP[CP_C2, j], CP[CP_C3, j], CP[CP_M_T2, j], CP[CP_H_T, j],
        CP[CP_J_T2, j], CP[CP_F, j], CS[CS_A1, j], CS[CS_A2, j], CS[CS_A3, j], CS[CS_PD1, j],
        CS[CS_PD2, j], CS[CS_E1, j], CS[CS_E2, j], p_d, e)


@njit(inline="always", error_model="numpy")  # part of its callers' code only
def servo_commit(CP, CS, j, p_d, e, tau, carry):
    """Joint ``j``'s state one sample on, after :func:`servo_command`, with ``τ`` the force
    applied: ``a(k)`` by (36e) (SPID: ``I(k)``, the ``carry``; τ plays no part in (7)), then
    every lag aged, as the controllers' ``step`` does."""
    if CP[CP_SPID, j] != 0.0:
        CS[CS_I, j] = carry
    else:
        a = psmc2_proxy(CP[CP_E1, j], CP[CP_B, j], CP[CP_T2, j], CP[CP_D, j], CS[CS_A1, j],
                        CS[CS_A2, j], tau, carry)
        CS[CS_A3, j] = CS[CS_A2, j]
        CS[CS_A2, j] = CS[CS_A1, j]
        CS[CS_A1, j] = a
        CS[CS_E2, j] = CS[CS_E1, j]
    CS[CS_PD2, j] = CS[CS_PD1, j]
    CS[CS_PD1, j] = p_d
    CS[CS_E1, j] = e


@njit(inline="always", error_model="numpy")  # part of its callers' code only
def servo_joint(CP, CS, j, p_d, e):
    """The servo of joint ``j``, one sample: :func:`servo_command`, then :func:`servo_commit`
    with its own (36d) τ, i.e. :func:`app.run.control_laws_jit.psmc2_step` or ``spid_step``.
    Returns ``(τ, σ, τ*)``."""
    tau, sigma, tau_star, carry = servo_command(CP, CS, j, p_d, e)
    servo_commit(CP, CS, j, p_d, e, tau, carry)
    return tau, sigma, tau_star


@njit(cache=True)
def servo_command_into(CP, CS, p_d, e, out):
    """:func:`servo_command` for every joint: ``out`` rows τ, σ, τ*, carry (the state as it
    was; the transpose-Jacobian lanes, :mod:`app.run.task_jt`)."""
    for j in range(p_d.shape[0]):
        out[0, j], out[1, j], out[2, j], out[3, j] = servo_command(CP, CS, j, p_d[j], e[j])


@njit(cache=True)
def servo_commit_into(CP, CS, p_d, e, tau, carry):
    """:func:`servo_commit` for every joint, ``tau`` the forces applied."""
    for j in range(p_d.shape[0]):
        servo_commit(CP, CS, j, p_d[j], e[j], tau[j], carry[j])


@njit(cache=True, inline="always")
def control_into(CP, CS, p, f, f_d, out, sat):
    """(40) then (36)/(7) for every joint; ``out`` rows: p, p_d, τ, f, f_d, σ, τ*; ``sat``
    the saturation flags (bools, or 1.0 / 0.0 in a float row: the lanes pass ``out[7]``).

    The rows of ``CP`` and ``CS`` are named in :mod:`app.run.kernel_buffers`.
    """
    n = p.shape[0]
    for j in range(n):
        pd, CS[CS_V_D, j] = virtual_object_limited(  # (40), p_d(k) from p_d(k-1)
            CP[CP_C_A, j], CP[CP_C_B, j], CP[CP_T, j], CP[CP_V_MAX, j], CP[CP_P_MIN, j],
            CP[CP_P_MAX, j], CS[CS_PD1, j], CS[CS_V_D, j], f[j], f_d[j])
        tau, sigma, tau_star = servo_joint(CP, CS, j, pd, pd - p[j])
        out[0, j] = p[j]
        out[1, j] = pd
        out[2, j] = tau
        out[3, j] = f[j]
        out[4, j] = f_d[j]
        out[5, j] = sigma
        out[6, j] = tau_star
        sat[j] = abs(tau) >= CP[CP_F_SAT, j]


@njit(cache=True)
def lane_step(CP, CS, f_d, out, sat, PP, act, X, Xn, M, nle, JF):
    """One lane sample: :func:`control_into` on ``p = q[act]``, ``f = JF[1]``, then
    :func:`dynamics_into` with the servo torque on the moving joints. Returns its status."""
    n = act.shape[0]
    nv = X.shape[1]
    ws = np.empty(lane_ws_size(nv, n))
    return lane_step_ws(CP, CS, f_d, out, sat, PP, act, X, Xn, M, nle, JF, ws)


@njit(cache=True)
def lane_ws_size(nv, n):
    """Length of :func:`lane_step_ws`'s work array."""
    return 2 * n + nv + dynamics_ws_size(nv, n)  # p, f, tau, then dynamics_ws's array


@njit(inline="always")  # part of its callers' code only: not cached alone
def lane_step_ws(CP, CS, f_d, out, sat, PP, act, X, Xn, M, nle, JF, ws):
    """:func:`lane_step` with its work array ``ws`` given (:func:`lane_ws_size` numbers)."""
    n = act.shape[0]
    nv = X.shape[1]
    p = ws[:n]
    for a in range(n):
        p[a] = X[0, act[a]]
    f = ws[n : 2 * n]
    f[:] = JF[1, :n]  # contiguous: the same compiled control_into as from Python
    control_into(CP, CS, p, f, f_d, out, sat)
    tau = ws[2 * n : 2 * n + nv]
    tau[:] = 0.0
    for a in range(n):
        tau[act[a]] = out[2, a]
    return dynamics_ws(PP, act, X, Xn, M, nle, tau, JF[0], ws[2 * n + nv :])


@njit(cache=True)
def lane_step_fk(CP, CS, f_d, out, sat, PP, X, Xn, M, nle, JF, KIN, FP, target, EP, OB, JFn, J):
    """:func:`lane_step`, then :func:`observe_fk` at the new state (ideal sensor; the hand
    acts while ``EP[EP_HAND_ON]`` is 1): the whole closed-loop sample in one call."""
    act = PP[PP_ACTIVE, : CP.shape[1]].astype(np.int64)
    status = lane_step(CP, CS, f_d, out, sat, PP, act, X, Xn, M, nle, JF)
    observe_fk(KIN, FP, Xn, J, target, EP[EP_HAND_ON] != 0.0, EP, act, OB, JFn, True)
    return status


@njit(inline="always")  # part of its callers' code only: not cached alone
def arm_views(A):
    """The sections of a lane's plant buffer ``A`` (:func:`arm_layout`) as views:
    ``PP, X, Xn, JF, J, EP, OB, KIN, FP, WS``."""
    nv, nc, n_ep = int(A[0]), int(A[2]), int(A[3])
    w = max(nv, 8)
    o = N_HEAD
    PP = A[o : o + 6 * w].reshape(6, w)
    o += 6 * w
    rows = A[o : o + 13 * nv].reshape(13, nv)  # X, Xn, JF, J: one reshape, then rows
    X = rows[0:4]
    Xn = rows[4:8]
    JF = rows[8:10]
    J = rows[10:13]
    o += 13 * nv
    EP = A[o : o + n_ep]
    o += n_ep
    OB = A[o : o + 18].reshape(6, 3)
    o += 18
    KIN = A[o : o + 18 * nc].reshape(nc, 18)
    o += 18 * nc
    FP = A[o : o + 12]
    o += 12
    n = int(A[1])
    WS = A[o : o + lane_ws_size(nv, n)]
    return PP, X, Xn, JF, J, EP, OB, KIN, FP, WS


@njit(cache=True)
def lane_sample(C, A, M, nle, target, has_target, out):
    """:func:`lane_step_fk` on one lane's buffers ``C`` (control) and ``A`` (plant), in place:
    the new state is computed into ``A``'s scratch, then copied over ``X``; ``JF``, ``OB`` and
    ``J`` are overwritten after the step has read them. ``out`` (8, n) receives the sample's
    signals: the rows of :func:`control_into`, then the saturation flags as 1.0 / 0.0.
    Returns :func:`lane_step`'s status."""
    PP, X, Xn, JF, J, EP, OB, KIN, FP, WS = arm_views(A)
    n = C.shape[1]
    CP = C[:N_CP]
    CS = C[N_CP : N_CP + N_CS]
    act = PP[PP_ACTIVE, :n].astype(np.int64)
    status = lane_step_ws(CP, CS, C[N_CP + N_CS], out, out[7], PP, act, X, Xn, M, nle, JF, WS)
    observe_fk(KIN, FP, Xn, J, target, has_target, EP, act, OB, JF, True)
    X[:, :] = Xn
    return status


# numba's cache checks only this file; these kernels compile plants.arm_physics's (and the
# friction and kinematics kernels it calls) in, so its
# changes must make their cache stale too (plants/numba_cache.py); so must the buffers' named
# indices (plants.arm_buffers, app.run.kernel_buffers), compiled in as constants.
numba_cache.depends_on(numba_cache.kernels_of(sys.modules[__name__]), plants.arm_physics,
                        app.run.control_laws_jit,
                        plants.arm_friction_kernel, plants.arm_kinematics, plants.arm_buffers,
                        app.run.kernel_buffers)

#: Rough CPU seconds to compile this module's own kernels on a cold cache (app/run/warm.py).
WARM_UP_COLD_S = 5.0


def warm_up() -> float:
    """Compile (or load from numba's cache) these kernels and the plant's, with the argument
    types that :mod:`app.run.arm_lanes` passes; seconds taken."""
    t0 = time.perf_counter()
    if not AVAILABLE:
        return 0.0
    _warm_up_plant()
    nv = 2
    b = dummy_plant_buffers(nv)
    PP, act, X, Xn, M, JF = b["PP"], b["act"], b["X"], b["Xn"], b["M"], b["JF"]
    KIN, FP, J = b["KIN"], b["FP"], b["J"]
    CP = np.zeros((N_CP, nv))
    CP[CP_P_MIN], CP[CP_P_MAX], CP[CP_V_MAX] = -np.inf, np.inf, np.inf
    CP[CP_D] = 1.0  # (36e)'s denominator, > 0 as validated gains make it
    CS = np.zeros((N_CS, nv))
    out = np.empty((8, nv))
    sat = np.empty(nv, np.bool_)  # JointControl.step's flags; the lanes use out[7]
    lane_step(CP, CS, np.zeros(nv), out, out[7], PP, act, X, Xn, M, np.zeros(nv), JF)
    control_into(CP, CS, np.zeros(nv), np.zeros(nv), np.zeros(nv), out, sat)
    four = np.empty((4, nv))
    servo_command_into(CP, CS, np.zeros(nv), np.zeros(nv), four)
    servo_commit_into(CP, CS, np.zeros(nv), np.zeros(nv), four[0], four[3])
    lane_step_fk(CP, CS, np.zeros(nv), out, out[7], PP, X, Xn, M, np.zeros(nv), JF, KIN, FP,
                 np.zeros(3), b["EP"], b["OB"], np.empty((2, nv)), J)
    n_ep = N_EP  # at least the plant's EP (its length does not change the compiled types)
    lay = arm_layout(nv, nv, nv, n_ep)
    A = np.zeros(lay["size"][0])
    A[:N_HEAD] = nv, nv, nv, n_ep
    for name, arr in (("PP", PP), ("KIN", KIN), ("FP", FP)):
        o, shape = lay[name]
        A[o : o + arr.size] = arr.ravel()
    C = np.zeros((N_C, nv))
    C[:N_CP] = CP
    lane_sample(C, A, M, np.zeros(nv), np.zeros(3), False, out)
    return time.perf_counter() - t0


__all__ = ["ARM_SECTIONS", "AVAILABLE", "N_C", "N_CP", "N_CS", "N_HEAD", "arm_layout", "arm_views",
           "control_into", "lane_sample", "lane_step", "lane_step_fk", "lane_step_ws",
           "lane_ws_size", "servo_command", "servo_command_into", "servo_commit",
           "servo_commit_into", "servo_joint", "warm_up"]
