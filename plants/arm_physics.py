"""numba kernels of the arm's per-sample physics (the fast path of :mod:`plants.arm`).

Everything per joint that one arm sample's physics needs, apart from pinocchio's ``crba``,
``nonLinearEffects`` and ``computeFrameJacobian``, compiled with ``numba.njit(cache=True)``:

* :func:`dynamics_into` - soft limits, the implicit viscous + exact coupled Coulomb friction
  (:func:`plants.arm.solve_friction`, ported loop for loop) and the semi-implicit Euler step;
* :func:`observe_into` - tool velocity ``J v``, the capped hand spring-damper, the wall / pole
  penalty contact (:mod:`plants.task_env`, same laws), the ideal sensor and ``Jᵀ f``;
* :func:`tool_kinematics` / :func:`observe_fk` - the tool point's forward kinematics and
  Jacobian, then :func:`observe_into`.

No control law lives here: the compiled servo + admittance sample that calls these kernels is
:mod:`app.run.joint_servo_kernel`. The laws are those of the modules named above (the numpy path
of :mod:`plants.arm` is the reference; tests compare both paths). If numba cannot be imported,
:data:`AVAILABLE` is False and :mod:`plants.arm` keeps its numpy path. ``PSMC_TUNER_NUMBA=0``
in the environment disables the kernels too.

Array layouts (float64, C order; ``nv`` joints, ``n`` = dof moving joints):

``PP`` (6, max(nv, 8)) plant parameters and ``EP`` (32,) the interaction (environment, hand,
ground): their rows and slots are named in :mod:`plants.arm_buffers`.
``X`` (4, nv) plant state: q, v, λ (first n), the remembered sign pattern of the moving joints
(first n; 0 = stuck).
``OB`` (6, 3): x, ẋ, f_hand, f_env, f_true, f_sensor. ``JF`` (2, nv): ``Jᵀ f_true``, and
``(Jᵀ f_sensor)`` of the moving joints (first n).
"""

from __future__ import annotations

import math
import sys
import time

import numpy as np

import plants.arm_buffers
from plants import arm_friction_kernel, arm_kinematics, numba_cache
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
    EP_HAND_DAMPING,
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
    LAW_RUBBER,
    PP_COULOMB,
    PP_LOWER,
    PP_SCALARS,
    PP_UPPER,
    PP_VISCOUS,
    PS_CHECK_LIMITS,
    PS_FRICTIONLESS,
    PS_H,
    PS_LIMIT_DAMPING,
    PS_LIMIT_STIFFNESS,
    dummy_plant_buffers,
)
from plants.arm_friction_kernel import (  # noqa: F401 - importable from plants.arm_physics
    MAX_PIVOTS,
    MAX_SWEEPS,
    chol_solve_into,
    cholesky_into,
    cholesky_inverse,
    solve_friction,
    solve_small,
    warm_kernels,
)
from plants.arm_kinematics import (  # noqa: F401 - importable from plants.arm_physics
    AXIS_CODES,
    chain_fk,
    kinematic_chain,
    tool_from_fk,
    tool_kinematics,
)
from plants.jit import AVAILABLE, njit

RUBBER_C3, RUBBER_EXPONENT, RUBBER_C1 = 7.02e7, 3.28, 600.0


# ---------------------------------------------------------------------------------------
# dynamics: one (sub)step
# ---------------------------------------------------------------------------------------


@njit(cache=True)
def dynamics_ws_size(nv, n):
    """Length of the work array of :func:`dynamics_ws` (``nv`` joints, ``n`` moving)."""
    return nv + 2 * n * n + 5 * n


@njit(cache=True)
def dynamics_into(PP, act, X, Xn, M, nle, tau, JTf):
    """One semi-implicit step of :mod:`plants.arm` from state ``X`` into ``Xn``.

    ``M`` is pinocchio's CRBA of the dynamics model (armature + h D on the diagonal),
    ``nle`` its ``C(q, v) v (+ g)``, ``tau`` the full servo torque (nv,), ``JTf`` ``Jᵀ f``.
    Returns a status: bit 0 the state is finite and below the runaway bound, bit 1 every
    joint is at rest after the step.
    """
    ws = np.empty(dynamics_ws_size(X.shape[1], act.shape[0]))
    return dynamics_ws(PP, act, X, Xn, M, nle, tau, JTf, ws)


@njit(inline="always")  # part of its callers' code only: not cached alone
def dynamics_ws(PP, act, X, Xn, M, nle, tau, JTf, ws):
    """:func:`dynamics_into` with its work array ``ws`` given (:func:`dynamics_ws_size`
    numbers; a caller stepping every sample keeps one and saves the allocations)."""
    nv = X.shape[1]
    n = act.shape[0]
    o = nv + 2 * n * n
    tau_net = ws[:nv]
    A = ws[nv : nv + n * n].reshape(n, n)
    W = ws[nv + n * n : o].reshape(n, n)
    va = ws[o : o + n]
    rhs = ws[o + n : o + 2 * n]
    u = ws[o + 2 * n : o + 3 * n]
    v_new = ws[o + 3 * n : o + 4 * n]
    lam = ws[o + 4 * n : o + 5 * n]
    h = PP[PP_SCALARS, PS_H]
    klim, dlim = PP[PP_SCALARS, PS_LIMIT_STIFFNESS], PP[PP_SCALARS, PS_LIMIT_DAMPING]
    check_limits = PP[PP_SCALARS, PS_CHECK_LIMITS] != 0.0
    frictionless = PP[PP_SCALARS, PS_FRICTIONLESS] != 0.0
    for i in range(nv):
        t = tau[i] - nle[i]
        t -= JTf[i]
        if check_limits:
            q, vi = X[0, i], X[1, i]
            if q > PP[PP_UPPER, i]:
                t += -klim * (q - PP[PP_UPPER, i]) - dlim * vi
            elif q < PP[PP_LOWER, i]:
                t += klim * (PP[PP_LOWER, i] - q) - dlim * vi
        tau_net[i] = t
    for a in range(n):
        for b in range(n):
            A[a, b] = M[act[a], act[b]]
    if not cholesky_inverse(A, W):  # not SPD numerically: column by column, with pivoting
        e = np.zeros(n)
        col = np.empty(n)
        for b in range(n):
            e[:] = 0.0
            e[b] = 1.0
            solve_small(A, e, col)
            W[:, b] = col
    for a in range(n):
        i = act[a]
        va[a] = X[1, i]
        rhs[a] = h * tau_net[i] - PP[PP_VISCOUS, i] * X[1, i]
    for a in range(n):
        s = 0.0
        for b in range(n):
            s += W[a, b] * rhs[b]
        u[a] = va[a] + s
    for a in range(n):
        lam[a] = X[2, a]
        Xn[3, a] = X[3, a]
    c = PP[PP_COULOMB, :n]  # read only below, as is the remembered sign pattern X[3, :n]
    if frictionless:
        for a in range(n):
            v_new[a] = u[a]
    elif not warm_kernels(W, u, c, X[3, :n], v_new, lam):
        stuck = np.empty(n, np.bool_)
        sign = np.empty(n)
        all_stuck = True
        for a in range(n):
            stuck[a] = va[a] == 0.0
            sign[a] = np.sign(va[a])
            all_stuck = all_stuck and stuck[a]
        wu = np.empty(n)
        for a in range(n):
            wu[a] = h * tau_net[act[a]]
        solve_friction(W, A, u, c, stuck, sign, all_stuck, wu, v_new, lam)
        for a in range(n):
            Xn[3, a] = np.sign(v_new[a])
    for i in range(nv):
        Xn[1, i] = 0.0
    for a in range(n):
        Xn[1, act[a]] = v_new[a]
        Xn[2, a] = lam[a]
    for a in range(n, nv):
        Xn[2, a] = X[2, a]
        Xn[3, a] = X[3, a]
    vv = 0.0
    qq = 0.0
    rest = True
    for i in range(nv):
        Xn[0, i] = X[0, i] + h * Xn[1, i]
        vv += Xn[1, i] * Xn[1, i]
        qq += Xn[0, i] * Xn[0, i]
        rest = rest and Xn[1, i] == 0.0
    status = 1 if (vv < 1e6 and math.isfinite(qq)) else 0
    if rest:
        status |= 2
    return status


# ---------------------------------------------------------------------------------------
# interaction: hand, environment, sensor, Jᵀ f
# ---------------------------------------------------------------------------------------


@njit(cache=True)
def _phi(law, k, depth):
    if law == LAW_RUBBER:
        return RUBBER_C3 * depth**RUBBER_EXPONENT + RUBBER_C1 * depth
    return k * depth


@njit(cache=True)
def _ground_push(EP, plane, z, vz):
    """Normal force [N] of the ground (surface at ``plane``) on a point at height ``z``
    moving at ``vz``: the linear penalty law of :class:`plants.task_env.PlaneWall` with
    normal +z (0: no contact)."""
    delta = plane - z
    if delta <= 0.0:
        return 0.0
    push = EP[EP_GROUND_STIFFNESS] * delta - EP[EP_GROUND_DAMPING] * vz
    return push if push > 0.0 else 0.0


@njit(cache=True, inline="always")
def observe_into(J, xw, v, target, has_target, EP, act, OB, JF, ideal):
    """Tool velocity, hand and contact forces, ideal sensor, ``Jᵀ f`` (rows of ``OB``, ``JF``).

    ``J`` is the world-aligned frame Jacobian (6, nv) (rows 0-2 used), ``xw`` the tool
    point. With ``ideal`` False the sensor rows are left for the caller.
    """
    nv = v.shape[0]
    for r in range(3):
        OB[0, r] = xw[r]
        s = 0.0
        for i in range(nv):
            s += J[r, i] * v[i]
        OB[1, r] = s
    # hand: force on the robot h = cap(K (x_h - x) - D xdot); f_hand = -h
    if has_target:
        k, dmp, fmax = EP[EP_HAND_STIFFNESS], EP[EP_HAND_DAMPING], EP[EP_HAND_MAX_FORCE]
        hx = k * (target[0] - OB[0, 0]) - dmp * OB[1, 0]
        hy = k * (target[1] - OB[0, 1]) - dmp * OB[1, 1]
        hz = k * (target[2] - OB[0, 2]) - dmp * OB[1, 2]
        norm = math.sqrt(hx * hx + hy * hy + hz * hz)
        if norm > fmax:
            sc = fmax / norm
            hx, hy, hz = hx * sc, hy * sc, hz * sc
        OB[2, 0], OB[2, 1], OB[2, 2] = -hx, -hy, -hz
    else:
        OB[2, 0], OB[2, 1], OB[2, 2] = 0.0, 0.0, 0.0
    # environment (plants.task_env): f_env robot -> environment
    kind = EP[EP_KIND]
    OB[3, 0], OB[3, 1], OB[3, 2] = 0.0, 0.0, 0.0
    if kind == ENV_WALL:  # PlaneWall
        nx, ny, nz = EP[EP_WALL_NORMAL], EP[EP_WALL_NORMAL + 1], EP[EP_WALL_NORMAL + 2]
        delta = -(nx * (OB[0, 0] - EP[EP_WALL_POINT]) + ny * (OB[0, 1] - EP[EP_WALL_POINT + 1])
                  + nz * (OB[0, 2] - EP[EP_WALL_POINT + 2]))
        if delta > 0.0:
            vn = nx * OB[1, 0] + ny * OB[1, 1] + nz * OB[1, 2]
            push = _phi(EP[EP_LAW], EP[EP_STIFFNESS], delta) - EP[EP_DAMPING] * vn
            if push > 0.0:
                OB[3, 0], OB[3, 1], OB[3, 2] = -push * nx, -push * ny, -push * nz
    elif kind == ENV_POLE:  # Pole
        z = OB[0, 2]
        if z >= EP[EP_POLE_Z_MIN] and z <= EP[EP_POLE_Z_MAX]:
            dx, dy = OB[0, 0] - EP[EP_POLE_CENTER], OB[0, 1] - EP[EP_POLE_CENTER + 1]
            r = math.hypot(dx, dy)
            delta = EP[EP_POLE_REACH] - r
            if delta > 0.0:
                if r > 0.0:
                    nx, ny = dx / r, dy / r
                else:
                    nx, ny = 1.0, 0.0
                approach = -(nx * OB[1, 0] + ny * OB[1, 1])
                push = _phi(EP[EP_LAW], EP[EP_STIFFNESS], delta) + EP[EP_DAMPING] * approach
                if push > 0.0:
                    OB[3, 0], OB[3, 1] = -push * nx, -push * ny
    elif kind == ENV_GIVEN:
        OB[3, 0], OB[3, 1], OB[3, 2] = EP[EP_F_GIVEN], EP[EP_F_GIVEN + 1], EP[EP_F_GIVEN + 2]
    if EP[EP_GROUND_ON] != 0.0:  # the ground plane under the tool point (in f_env: sensed)
        push = _ground_push(EP, EP[EP_GROUND_HEIGHT], OB[0, 2], OB[1, 2])
        if push > 0.0:
            OB[3, 2] -= push
    for r in range(3):
        OB[4, r] = OB[2, r] + OB[3, r]
    for i in range(nv):
        s = 0.0
        for r in range(3):
            s += J[r, i] * OB[4, r]
        JF[0, i] = s
    if ideal:
        for r in range(3):
            OB[5, r] = OB[4, r]
        for a in range(act.shape[0]):
            JF[1, a] = JF[0, act[a]]


# ---------------------------------------------------------------------------------------
# kinematics: the tool point and its world-aligned Jacobian (serial revolute chains)
# ---------------------------------------------------------------------------------------

@njit(cache=True, inline="always")
def observe_fk(KIN, FP, X, J, target, has_target, EP, act, OB, JF, ideal):
    """:func:`tool_kinematics` at ``X``'s q, then :func:`observe_into` (no pinocchio call),
    then the ground on the joints' origins (:func:`ground_into`) if it is on."""
    nc = KIN.shape[0]
    oR = np.empty((nc, 3, 3))
    op = np.empty((nc, 3))
    xw = np.empty(3)
    chain_fk(KIN, X[0], oR, op)
    tool_from_fk(KIN, FP, oR, op, J, xw)
    observe_into(J, xw, X[1], target, has_target, EP, act, OB, JF, ideal)
    if EP[EP_GROUND_ON] != 0.0:
        ground_into(KIN, oR, op, X[1], EP, act, JF, ideal)


@njit(cache=True)
def ground_into(KIN, oR, op, v, EP, act, JF, ideal):
    """The ground plane's push on the origins of chain joints ``EP[EP_GROUND_FIRST_ROW]`` on
    (the elbow and the wrist of a UR), added to ``JF[0] = Jᵀ f_true`` (the dynamics) and, with
    ``ideal``, to the joint-space reading ``JF[1]``: the admittance feels a body contact as a robot
    with joint-torque sensing would (a wrist sensor alone would not see it).

    Point c: ``J_c[:, i] = ω_i × (p_c − p_i)`` for the chain joints i before c; only the
    vertical row is needed (the ground's normal is +z, its force robot -> ground ``−N e_z``).
    """
    nc = KIN.shape[0]
    for c in range(int(EP[EP_GROUND_FIRST_ROW]), nc):
        vz = 0.0
        for i in range(c):
            w0 = oR[i, 0, 0] * KIN[i, 15] + oR[i, 0, 1] * KIN[i, 16] + oR[i, 0, 2] * KIN[i, 17]
            w1 = oR[i, 1, 0] * KIN[i, 15] + oR[i, 1, 1] * KIN[i, 16] + oR[i, 1, 2] * KIN[i, 17]
            vz += (w0 * (op[c, 1] - op[i, 1]) - w1 * (op[c, 0] - op[i, 0])) * v[int(KIN[i, 1])]
        push = _ground_push(EP, EP[EP_GROUND_LINK_HEIGHT], op[c, 2], vz)
        if push <= 0.0:
            continue
        for i in range(c):
            w0 = oR[i, 0, 0] * KIN[i, 15] + oR[i, 0, 1] * KIN[i, 16] + oR[i, 0, 2] * KIN[i, 17]
            w1 = oR[i, 1, 0] * KIN[i, 15] + oR[i, 1, 1] * KIN[i, 16] + oR[i, 1, 2] * KIN[i, 17]
            tq = -(w0 * (op[c, 1] - op[i, 1]) - w1 * (op[c, 0] - op[i, 0])) * push
            vi = int(KIN[i, 1])
            JF[0, vi] += tq
            if ideal:
                for a in range(act.shape[0]):
                    if act[a] == vi:
                        JF[1, a] += tq


# numba's cache checks only this file; the buffers' named indices are compiled in as constants,
# so a change of plants.arm_buffers must make the cache stale too (plants/numba_cache.py).
numba_cache.depends_on(numba_cache.kernels_of(sys.modules[__name__]), plants.arm_buffers,
                        arm_friction_kernel, arm_kinematics)

#: Rough CPU seconds to compile these kernels on a cold cache (app/run/warm.py's progress).
WARM_UP_COLD_S = 15.0


def warm_up() -> float:
    """Compile (or load from numba's cache) the kernels that :mod:`plants.arm` calls, with
    the argument types it passes; seconds taken."""
    t0 = time.perf_counter()
    if not AVAILABLE:
        return 0.0
    nv = 2
    b = dummy_plant_buffers(nv)
    PP, act, X, Xn, M, JF = b["PP"], b["act"], b["X"], b["Xn"], b["M"], b["JF"]
    KIN, FP, J, EP, OB = b["KIN"], b["FP"], b["J"], b["EP"], b["OB"]
    dynamics_into(PP, act, X, Xn, M, np.zeros(nv), np.zeros(nv), JF[0])
    observe_fk(KIN, FP, X, J, np.zeros(3), False, EP, act, OB, JF, True)
    EP[EP_GROUND_ON], EP[EP_GROUND_FIRST_ROW] = 1.0, 1.0
    observe_fk(KIN, FP, X, J, np.zeros(3), False, EP, act, OB, JF, True)
    observe_into(np.zeros((6, nv)), np.zeros(3), np.zeros(nv), np.zeros(3), False, EP, act, OB,
                 JF, True)  # chains with other joints, environments called from Python
    tool_kinematics(KIN, FP, X[0], J, np.empty(3))  # the tool point alone (tests, tools)
    return time.perf_counter() - t0


__all__ = [
    "AVAILABLE",
    "chain_fk",
    "dynamics_into",
    "dynamics_ws",
    "dynamics_ws_size",
    "ground_into",
    "kinematic_chain",
    "observe_fk",
    "observe_into",
    "solve_friction",
    "tool_kinematics",
    "warm_up",
]
