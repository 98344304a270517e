"""The compiled closed-loop arm sample: admittance (40) + servo (36)/(7), then the arm's physics.

The control laws live in :mod:`controllers`; this is their compiled copy for the arm's lanes
(:class:`app.run.arm_lanes.JointControl` builds the coefficient rows from
``servo.effective_gains`` and the admittance's ``m, b``; tests pin both to :mod:`controllers`).
The physics kernels it calls (:func:`plants.arm_physics.dynamics_into`,
:func:`plants.arm_physics.observe_fk`) stay in :mod:`plants`, which knows no controller.

* :func:`control_into` - the virtual object (40) and the servo (36) (PSMC2 family) or (7)
  (SPID) for all joints;
* :func:`lane_step` - :func:`control_into` then :func:`plants.arm_physics.dynamics_into`;
* :func:`lane_step_fk` - :func:`lane_step` then :func:`plants.arm_physics.observe_fk`: the whole
  closed-loop sample in one call;
* :func:`lane_sample` - :func:`lane_step_fk` on a lane's two preallocated buffers, updated in
  place (what :class:`app.run.arm_lanes.ArmLane` calls once per sample: few arguments, so the
  call's dispatch stays small next to the physics).

``CP`` (46, n) servo + admittance coefficients, ``CS`` (13, n) their state (rows named in
:mod:`app.run.kernel_buffers`). Other layouts: :mod:`plants.arm_physics`, :mod:`plants.arm_buffers`.

A lane's buffers for :func:`lane_sample`:

* ``C`` (60, n): ``CP``, then ``CS``, then the desired force ``f_d`` (one row);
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
from app.run.control_laws_jit import servo_outputs, shift_history, virtual_object_limited
from app.run.kernel_buffers import (
    CP_C_A,
    CP_C_B,
    CP_F_SAT,
    CP_P_MAX,
    CP_P_MIN,
    CP_T,
    CP_V_MAX,
    CS_E,
    CS_PD,
    CS_V_D,
    N_C,
    N_CP,
    N_CS,
)
from plants import _numba_cache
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


@njit(cache=True, inline="always")
def control_into(CP, CS, p, f, f_d, out, sat):
    """(40) then (36)/(7) for every joint; ``out`` rows: p, p_d, τ, f, f_d, σ, τ*; ``sat``
    the saturation flags (bools, or 1.0 / 0.0 in a float row: the lanes pass ``out[7]``).

    The rows of ``CP`` and ``CS`` are named in :mod:`app.run.kernel_buffers`.
    """
    n = p.shape[0]
    for j in range(n):
        shift_history(CS, j)
        pd, CS[CS_V_D, j] = virtual_object_limited(  # (40), p_d(k) from p_d(k-1)
            CP[CP_C_A, j], CP[CP_C_B, j], CP[CP_T, j], CP[CP_V_MAX, j], CP[CP_P_MIN, j],
            CP[CP_P_MAX, j], CS[CS_PD + 1, j], CS[CS_V_D, j], f[j], f_d[j])
        CS[CS_PD, j] = pd
        CS[CS_E, j] = CS[CS_PD, j] - p[j]  # e(k)
        tau, r0, r1 = servo_outputs(CP, CS, j)
        out[0, j] = p[j]
        out[1, j] = CS[CS_PD, j]
        out[2, j] = tau
        out[3, j] = f[j]
        out[4, j] = f_d[j]
        out[5, j] = r1
        out[6, j] = r0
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
# changes must make their cache stale too (plants/_numba_cache.py); so must the buffers' named
# indices (plants.arm_buffers, app.run.kernel_buffers), compiled in as constants.
_numba_cache.depends_on(_numba_cache.kernels_of(sys.modules[__name__]), plants.arm_physics,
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
    CS = np.zeros((N_CS, nv))
    out = np.empty((8, nv))
    sat = np.empty(nv, np.bool_)  # JointControl.step's flags; the lanes use out[7]
    lane_step(CP, CS, np.zeros(nv), out, out[7], PP, act, X, Xn, M, np.zeros(nv), JF)
    control_into(CP, CS, np.zeros(nv), np.zeros(nv), np.zeros(nv), out, sat)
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
    C[CP_P_MIN], C[CP_P_MAX], C[CP_V_MAX] = -np.inf, np.inf, np.inf
    lane_sample(C, A, M, np.zeros(nv), np.zeros(3), False, out)
    return time.perf_counter() - t0


__all__ = ["ARM_SECTIONS", "AVAILABLE", "N_C", "N_CP", "N_CS", "N_HEAD", "arm_layout", "arm_views",
           "control_into", "lane_sample", "lane_step", "lane_step_fk", "lane_step_ws",
           "lane_ws_size", "warm_up"]
