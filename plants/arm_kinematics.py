"""numba kernels of the arm's forward kinematics: the tool point and its world-aligned
Jacobian on a serial revolute chain (moved from :mod:`plants.arm_physics`, whose
:func:`observe_fk` and :func:`ground_into` call them; the task-space sample calls them too).
:func:`kinematic_chain` turns a pinocchio model into the chain's buffers ``KIN`` and ``FP``.
"""

from __future__ import annotations

import math
import time

import numpy as np

from plants.arm_buffers import dummy_plant_buffers
from plants.jit import njit

AXIS_CODES = {"JointModelRX": 0.0, "JointModelRY": 1.0, "JointModelRZ": 2.0}


def kinematic_chain(model, frame_id: int):
    """``KIN`` (n_chain, 18) and ``FP`` (12,) for :func:`tool_kinematics`, or None if a
    joint on the way to the frame is not a revolute joint about a coordinate axis or a
    fixed unaligned axis (then :mod:`plants.arm` keeps pinocchio's Jacobian).

    Row c of ``KIN``: parent row (-1: the world), velocity index, axis code (0/1/2: x/y/z,
    3: unaligned), the joint placement's rotation (9, row major) and translation (3), the
    unit axis (3). ``FP``: the frame placement in its joint (rotation, translation).
    """
    frame = model.frames[frame_id]
    chain = []
    j = frame.parentJoint
    while j > 0:
        chain.append(j)
        j = model.parents[j]
    chain.reverse()
    KIN = np.zeros((len(chain), 18))
    for c, j in enumerate(chain):
        jm = model.joints[j]
        name = jm.shortname()
        if name in AXIS_CODES:
            code = AXIS_CODES[name]
            axis = np.zeros(3)
            axis[int(code)] = 1.0
        elif name == "JointModelRevoluteUnaligned":
            code, axis = 3.0, np.array(jm.extract().axis, float)
        else:
            return None
        if jm.nv != 1 or jm.nq != 1:
            return None
        par = model.parents[j]
        KIN[c, 0] = chain.index(par) if par > 0 else -1
        KIN[c, 1], KIN[c, 2] = jm.idx_v, code
        pl = model.jointPlacements[j]
        KIN[c, 3:12] = np.asarray(pl.rotation).reshape(9)
        KIN[c, 12:15] = pl.translation
        KIN[c, 15:18] = axis
    FP = np.zeros(12)
    FP[:9] = np.asarray(frame.placement.rotation).reshape(9)
    FP[9:] = frame.placement.translation
    return KIN, FP


@njit(cache=True)
def tool_kinematics(KIN, FP, q, J, x):
    """Forward kinematics along the chain (pinocchio's order: ``oMi = oMparent · placement ·
    R(q)``), the tool point ``x = p + R p_f`` and ``J[:, v] = ω × (x − p_joint)`` (3, nv)."""
    nc = KIN.shape[0]
    oR = np.empty((nc, 3, 3))
    op = np.empty((nc, 3))
    chain_fk(KIN, q, oR, op)
    tool_from_fk(KIN, FP, oR, op, J, x)


@njit(cache=True)
def chain_fk(KIN, q, oR, op):
    """World rotation ``oR[c]`` and origin ``op[c]`` of every joint of the chain at ``q``."""
    nc = KIN.shape[0]
    Rq = np.empty((3, 3))
    Rl = np.empty((3, 3))
    for c in range(nc):
        th = q[int(KIN[c, 1])]
        co, si = math.cos(th), math.sin(th)
        code = KIN[c, 2]
        if code == 0.0:
            Rq[0, 0], Rq[0, 1], Rq[0, 2] = 1.0, 0.0, 0.0
            Rq[1, 0], Rq[1, 1], Rq[1, 2] = 0.0, co, -si
            Rq[2, 0], Rq[2, 1], Rq[2, 2] = 0.0, si, co
        elif code == 1.0:
            Rq[0, 0], Rq[0, 1], Rq[0, 2] = co, 0.0, si
            Rq[1, 0], Rq[1, 1], Rq[1, 2] = 0.0, 1.0, 0.0
            Rq[2, 0], Rq[2, 1], Rq[2, 2] = -si, 0.0, co
        elif code == 2.0:
            Rq[0, 0], Rq[0, 1], Rq[0, 2] = co, -si, 0.0
            Rq[1, 0], Rq[1, 1], Rq[1, 2] = si, co, 0.0
            Rq[2, 0], Rq[2, 1], Rq[2, 2] = 0.0, 0.0, 1.0
        else:
            ax, ay, az = KIN[c, 15], KIN[c, 16], KIN[c, 17]
            t = 1.0 - co
            Rq[0, 0] = co + t * ax * ax
            Rq[0, 1] = t * ax * ay - si * az
            Rq[0, 2] = t * ax * az + si * ay
            Rq[1, 0] = t * ax * ay + si * az
            Rq[1, 1] = co + t * ay * ay
            Rq[1, 2] = t * ay * az - si * ax
            Rq[2, 0] = t * ax * az - si * ay
            Rq[2, 1] = t * ay * az + si * ax
            Rq[2, 2] = co + t * az * az
        for a in range(3):  # liMi rotation: placement · R(q)
            for b in range(3):
                Rl[a, b] = (KIN[c, 3 + 3 * a] * Rq[0, b] + KIN[c, 4 + 3 * a] * Rq[1, b]
                            + KIN[c, 5 + 3 * a] * Rq[2, b])
        par = int(KIN[c, 0])
        if par < 0:
            for a in range(3):
                op[c, a] = KIN[c, 12 + a]
                for b in range(3):
                    oR[c, a, b] = Rl[a, b]
        else:
            for a in range(3):
                op[c, a] = op[par, a] + (oR[par, a, 0] * KIN[c, 12] + oR[par, a, 1] * KIN[c, 13]
                                         + oR[par, a, 2] * KIN[c, 14])
                for b in range(3):
                    oR[c, a, b] = (oR[par, a, 0] * Rl[0, b] + oR[par, a, 1] * Rl[1, b]
                                   + oR[par, a, 2] * Rl[2, b])


@njit(cache=True)
def tool_from_fk(KIN, FP, oR, op, J, x):
    """The tool point ``x`` and its Jacobian ``J`` (3, nv) from :func:`chain_fk`'s output."""
    nc = KIN.shape[0]
    last = nc - 1
    for a in range(3):
        x[a] = op[last, a] + oR[last, a, 0] * FP[9] + oR[last, a, 1] * FP[10] \
            + oR[last, a, 2] * FP[11]
    for i in range(J.shape[1]):
        for a in range(3):
            J[a, i] = 0.0
    for c in range(nc):
        w0 = oR[c, 0, 0] * KIN[c, 15] + oR[c, 0, 1] * KIN[c, 16] + oR[c, 0, 2] * KIN[c, 17]
        w1 = oR[c, 1, 0] * KIN[c, 15] + oR[c, 1, 1] * KIN[c, 16] + oR[c, 1, 2] * KIN[c, 17]
        w2 = oR[c, 2, 0] * KIN[c, 15] + oR[c, 2, 1] * KIN[c, 16] + oR[c, 2, 2] * KIN[c, 17]
        d0, d1, d2 = x[0] - op[c, 0], x[1] - op[c, 1], x[2] - op[c, 2]
        i = int(KIN[c, 1])
        J[0, i] = w1 * d2 - w2 * d1
        J[1, i] = w2 * d0 - w0 * d2
        J[2, i] = w0 * d1 - w1 * d0



#: Rough CPU seconds to compile these kernels on a cold cache (app/run/warm.py's progress).
WARM_UP_COLD_S = 3.0


def warm_up() -> float:
    """Compile (or load from numba's cache) the kernels with the dummy plant's chain
    (:func:`plants.arm_buffers.dummy_plant_buffers`); seconds taken."""
    t0 = time.perf_counter()
    b = dummy_plant_buffers(2)
    tool_kinematics(b["KIN"], b["FP"], b["X"][0], b["J"], np.empty(3))
    return time.perf_counter() - t0
