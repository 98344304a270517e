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
import os
import sys
import time

import numpy as np

import plants.arm_buffers
from plants import _numba_cache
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

try:
    if os.environ.get("PSMC_TUNER_NUMBA", "1") == "0":
        raise ImportError("disabled by PSMC_TUNER_NUMBA=0")
    from numba import njit

    AVAILABLE = True
except ImportError:  # pragma: no cover - exercised only without numba
    AVAILABLE = False

    def njit(*args, **kwargs):  # type: ignore[no-redef]
        """Stand-in: the functions stay plain Python (never called by plants.arm)."""
        if args and callable(args[0]):
            return args[0]
        return lambda f: f


RUBBER_C3, RUBBER_EXPONENT, RUBBER_C1 = 7.02e7, 3.28, 600.0
MAX_PIVOTS, MAX_SWEEPS = 8, 500


# ---------------------------------------------------------------------------------------
# small dense linear algebra (n <= a dozen)
# ---------------------------------------------------------------------------------------


@njit(inline="always")  # part of its callers' code only: not cached alone
def cholesky_into(A, L):
    """``A = L Lᵀ`` for SPD ``A`` (n, n), ``L`` lower triangular (its upper part zeroed);
    False if a pivot is not positive (``L`` then partly written)."""
    n = A.shape[0]
    for j in range(n):
        s = A[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if not s > 0.0:
            return False
        d = math.sqrt(s)
        L[j, j] = d
        for i in range(j + 1, n):
            t = A[i, j]
            for k in range(j):
                t -= L[i, k] * L[j, k]
            L[i, j] = t / d
        for i in range(j):
            L[i, j] = 0.0
    return True


@njit(inline="always")  # part of its callers' code only: not cached alone
def _cholesky_inverse(A, W):
    """``W = A⁻¹`` for SPD ``A`` (n, n) by Cholesky; returns False if A is not SPD."""
    n = A.shape[0]
    L = np.zeros((n, n))
    if not cholesky_into(A, L):
        return False
    # inverse of L (lower), then W = L⁻ᵀ L⁻¹
    Li = np.zeros((n, n))
    for j in range(n):
        Li[j, j] = 1.0 / L[j, j]
        for i in range(j + 1, n):
            s = 0.0
            for k in range(j, i):
                s -= L[i, k] * Li[k, j]
            Li[i, j] = s / L[i, i]
    for i in range(n):
        for j in range(i + 1):
            s = 0.0
            for k in range(i, n):
                s += Li[k, i] * Li[k, j]
            W[i, j] = s
            W[j, i] = s
    return True


@njit(inline="always")  # part of its callers' code only: not cached alone
def chol_solve_into(L, b, x):
    """``x = (L Lᵀ)⁻¹ b`` for the factor ``L`` of :func:`cholesky_into` (``x`` may not be
    ``b``)."""
    n = L.shape[0]
    for i in range(n):
        s = b[i]
        for k in range(i):
            s -= L[i, k] * x[k]
        x[i] = s / L[i, i]
    for i in range(n - 1, -1, -1):
        s = x[i]
        for k in range(i + 1, n):
            s -= L[k, i] * x[k]
        x[i] = s / L[i, i]


@njit(cache=True)
def _solve_small(A, b, x):
    """``x = A⁻¹ b``: Cholesky, or Gaussian elimination with pivoting if A is not SPD."""
    n = A.shape[0]
    L = np.zeros((n, n))
    if cholesky_into(A, L):
        chol_solve_into(L, b, x)
        return
    G = A.copy()
    r = b.copy()
    for j in range(n):
        p = j
        for i in range(j + 1, n):
            if abs(G[i, j]) > abs(G[p, j]):
                p = i
        if p != j:
            for k in range(n):
                G[j, k], G[p, k] = G[p, k], G[j, k]
            r[j], r[p] = r[p], r[j]
        for i in range(j + 1, n):
            m = G[i, j] / G[j, j]
            for k in range(j, n):
                G[i, k] -= m * G[j, k]
            r[i] -= m * r[j]
    for i in range(n - 1, -1, -1):
        s = r[i]
        for k in range(i + 1, n):
            s -= G[i, k] * x[k]
        x[i] = s / G[i, i]


# ---------------------------------------------------------------------------------------
# exact implicit Coulomb friction (plants.arm.solve_friction, ported)
# ---------------------------------------------------------------------------------------


@njit(cache=True)
def _polish(W, A, u, c, stuck, sign, has_wu, wu, v, lam):
    """One active-set guess: solve for λ_S, set v; return (ok, flip_stuck, flip_slide)."""
    n = u.shape[0]
    n_stuck = 0
    for i in range(n):
        lam[i] = c[i] * sign[i]
        if stuck[i]:
            n_stuck += 1
    if n_stuck == 0:
        for i in range(n):
            s = u[i]
            for j in range(n):
                s -= W[i, j] * lam[j]
            v[i] = s
    elif n_stuck == n:
        for i in range(n):
            if has_wu:
                lam[i] = wu[i]
            else:  # W⁻¹ u = A u
                s = 0.0
                for j in range(n):
                    s += A[i, j] * u[j]
                lam[i] = s
            v[i] = 0.0
    else:
        r = np.empty(n)
        for i in range(n):
            s = u[i]
            for j in range(n):
                s -= W[i, j] * lam[j]
            r[i] = s
        S = np.empty(n_stuck, np.int64)
        k = 0
        for i in range(n):
            if stuck[i]:
                S[k] = i
                k += 1
        if n_stuck == 1:
            i = S[0]
            lam_i = r[i] / W[i, i]
            for j in range(n):
                v[j] = r[j] - W[j, i] * lam_i
            lam[i] = lam_i
        else:
            WS = np.empty((n_stuck, n_stuck))
            rS = np.empty(n_stuck)
            for a in range(n_stuck):
                rS[a] = r[S[a]]
                for b in range(n_stuck):
                    WS[a, b] = W[S[a], S[b]]
            lS = np.empty(n_stuck)
            _solve_small(WS, rS, lS)
            for j in range(n):
                s = r[j]
                for a in range(n_stuck):
                    s -= W[j, S[a]] * lS[a]
                v[j] = s
            for a in range(n_stuck):
                lam[S[a]] = lS[a]
        for a in range(n_stuck):
            v[S[a]] = 0.0
    flip_stuck = np.zeros(n, np.bool_)
    flip_slide = np.zeros(n, np.bool_)
    ok = True
    for i in range(n):
        if not (sign[i] * v[i] > 0.0 or stuck[i]):
            flip_stuck[i] = True
            ok = False
        if not abs(lam[i]) <= c[i]:
            flip_slide[i] = True
            ok = False
    return ok, flip_stuck, flip_slide


@njit(cache=True)
def solve_friction(W, A, u, c, stuck0, sign0, has_wu, wu, v, lam):
    """:func:`plants.arm.solve_friction` (block principal pivoting, then projected
    Gauss-Seidel polished the same way) writing ``v`` and ``λ``; ``A = W⁻¹``."""
    n = u.shape[0]
    if has_wu:
        rest = True
        for i in range(n):
            if not abs(wu[i]) <= c[i]:
                rest = False
        if rest:
            for i in range(n):
                v[i] = 0.0
                lam[i] = wu[i]
            return
    stuck = stuck0.copy()
    sign = sign0.copy()
    any_stuck = False
    all_sign = True
    for i in range(n):
        any_stuck = any_stuck or stuck[i]
        all_sign = all_sign and sign[i] != 0.0
    if not any_stuck and not all_sign:
        for i in range(n):
            if sign[i] == 0.0:
                sign[i] = np.sign(u[i])
            stuck[i] = sign[i] == 0.0
    for _ in range(MAX_PIVOTS):
        ok, flip_stuck, flip_slide = _polish(W, A, u, c, stuck, sign, has_wu, wu, v, lam)
        if ok:
            return
        for i in range(n):
            stuck[i] = (stuck[i] and not flip_slide[i]) or flip_stuck[i]
            if stuck[i]:
                sign[i] = 0.0
            elif flip_slide[i]:
                sign[i] = np.sign(lam[i])
    # projected Gauss-Seidel on λ, then polish its active set
    pl = np.zeros(n)
    pv = u.copy()
    v2 = np.empty(n)
    l2 = np.empty(n)
    for sweep in range(MAX_SWEEPS):
        for i in range(n):
            new = min(max(pl[i] + pv[i] / W[i, i], -c[i]), c[i])
            d = new - pl[i]
            if d != 0.0:
                for j in range(n):
                    pv[j] -= W[j, i] * d
                pl[i] = new
        if sweep % 5 == 4:
            for i in range(n):
                stuck[i] = abs(pl[i]) < c[i] * (1.0 - 1e-12)
                sign[i] = 0.0 if stuck[i] else np.sign(pl[i])
            ok, _, _ = _polish(W, A, u, c, stuck, sign, has_wu, wu, v2, l2)
            if ok:
                for i in range(n):
                    v[i] = v2[i]
                    lam[i] = l2[i]
                return
    for i in range(n):
        v[i] = pv[i]
        lam[i] = pl[i]


@njit(inline="always")  # part of its callers' code only: not cached alone
def _warm(W, u, c, sign, v, lam):
    """Last step's active set (``sign == 0``: stuck) if it still holds; else False."""
    n = u.shape[0]
    n_stuck = 0
    for i in range(n):
        if sign[i] == 0.0:
            n_stuck += 1
    if n_stuck == n:
        return False
    stuck = np.empty(n, np.bool_)
    for i in range(n):
        stuck[i] = sign[i] == 0.0
    ok, _, _ = _polish(W, W, u, c, stuck, sign, False, u, v, lam)
    return ok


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
    if not _cholesky_inverse(A, W):  # not SPD numerically: column by column, with pivoting
        e = np.zeros(n)
        col = np.empty(n)
        for b in range(n):
            e[:] = 0.0
            e[b] = 1.0
            _solve_small(A, e, col)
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
    elif not _warm(W, u, c, X[3, :n], v_new, lam):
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
# so a change of plants.arm_buffers must make the cache stale too (plants/_numba_cache.py).
_numba_cache.depends_on(_numba_cache.kernels_of(sys.modules[__name__]), plants.arm_buffers)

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
