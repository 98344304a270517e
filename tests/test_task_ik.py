"""Damped-least-squares IK of the task-space lanes (app.run.task_ik, app.run.task_kernel)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pinocchio as pin
import pytest

from app.run import task_kernel as tk
from app.run.task_ik import (
    DifferentialIK,
    IKParamError,
    IKParams,
    dls_damping,
    dls_solve,
    hold_pose,
    pose_error,
)
from controllers import exp3, log3
from plants.arm import Arm

RNG = np.random.default_rng(3)
pytestmark = pytest.mark.skipif(not tk.AVAILABLE, reason="numba is not installed")


@pytest.fixture(scope="module")
def arm():
    return Arm()


def _ik(arm, **kw):
    return DifferentialIK(arm.model, arm.tool_frame_id, 1e-3, IKParams(**kw))


# -- the compiled pieces against pinocchio and controllers -------------------------------------


def test_pose_jacobian_equals_pinocchio(arm):
    m, d = arm.model, arm.model.createData()
    for _ in range(20):
        q = RNG.uniform(-3, 3, arm.nv)
        J6, x, R = np.empty((6, arm.nv)), np.empty(3), np.empty((3, 3))
        tk.pose_jacobian(arm.buffers.KIN, arm.buffers.FP, q, x, R, J6)
        Jp = pin.computeFrameJacobian(m, d, q, arm.tool_frame_id, pin.LOCAL_WORLD_ALIGNED)
        np.testing.assert_allclose(J6, Jp, atol=1e-12)
        np.testing.assert_allclose(x, d.oMf[arm.tool_frame_id].translation, atol=1e-12)
        np.testing.assert_allclose(R, d.oMf[arm.tool_frame_id].rotation, atol=1e-12)


@pytest.mark.parametrize("th", [0.0, 1e-9, 1e-5, 0.3, 2.0, 2.5, math.pi - 1e-6, math.pi])
def test_compiled_so3_equals_controllers(th):
    for _ in range(5):
        a = RNG.normal(size=3)
        w = th * a / np.linalg.norm(a)
        R = np.empty((3, 3))
        tk.exp3_into(w[0], w[1], w[2], R)
        np.testing.assert_allclose(R, exp3(w), atol=1e-15)
        out = np.empty(3)
        tk.log3_into(R, out)
        np.testing.assert_allclose(out, log3(R), atol=1e-12)


def _compiled_step(arm, ik, q, xt, Rt):
    """One :func:`app.run.task_kernel.ik_step` with the parameters of ``ik``."""
    p = ik.params
    TP = np.zeros(tk.N_TP)
    TP[12:17] = ik.dt, p.damping, p.singular_threshold, p.hold_translation, p.hold_rotation
    TP[20:22] = p.max_translation, p.max_rotation
    JL = np.array([ik.lower, ik.upper, ik.velocity_limit * p.velocity_scale * ik.dt])
    TS = np.zeros(tk.N_TS)
    QD, PQ, JQ = np.array(q, float), np.zeros(12), np.zeros((6, arm.nv))
    tk.pose_jacobian(arm.buffers.KIN, arm.buffers.FP, QD, PQ[:3], PQ[3:].reshape(3, 3), JQ)
    ok = tk.ik_step(arm.buffers.KIN, arm.buffers.FP, TP, JL, TS, QD, PQ, JQ, np.asarray(xt, float),
                    np.ascontiguousarray(Rt, dtype=float))
    return QD, ok, TS


@pytest.mark.parametrize("case", ["free", "singular", "position_limit", "velocity_limit"])
def test_compiled_step_equals_reference(arm, case):
    q = arm.q0.copy()
    kw = {}
    ik = _ik(arm)
    if case == "singular":
        q[4] = 0.02
    x, R = ik.pose(q)
    xt, Rt = x + [0.004, -0.002, 0.003], exp3([0.01, 0.0, -0.02]) @ R
    if case == "position_limit":
        ik.lower = q - [0.0, 1e-4, 0.0, 0.0, 1e-5, 0.0] - 1.0
        ik.upper = q + [1e-4, 1e-4, 1.0, 1.0, 1.0, 1e-5]
    if case == "velocity_limit":
        xt = x + [0.05, 0.0, -0.03]
    ref = ik.step(q, xt, Rt, **kw)
    q_c, ok, TS = _compiled_step(arm, ik, q, xt, Rt)
    np.testing.assert_allclose(q_c, ref.q, rtol=0, atol=1e-10)
    assert ok == ref.reachable
    assert (TS[25] == 1.0) == ref.velocity_scaled
    assert TS[28] == ref.at_limit.sum()
    assert abs(TS[26] - ref.damping) < 1e-7
    if case == "position_limit":
        assert ref.at_limit.any()
    if case == "velocity_limit":
        assert ref.velocity_scaled
    if case == "singular":
        assert ref.damping > 0.0


def test_dls_is_the_pseudo_inverse_away_from_singularities(arm):
    ik = _ik(arm)
    J = ik.jacobian(arm.q0)
    e = RNG.normal(size=6) * 1e-3
    dq, lam = dls_solve(J, e, 0.2, 0.15)
    assert lam == 0.0
    np.testing.assert_allclose(dq, np.linalg.solve(J, e), rtol=1e-10, atol=1e-14)


def test_damping_is_bounded_and_continuous_in_sigma_min():
    s = np.linspace(0.0, 0.3, 3001)
    lam2 = np.array([dls_damping(v, 0.2, 0.15) for v in s])
    assert lam2[0] == pytest.approx(0.04) and np.all(lam2[s >= 0.15] == 0.0)
    assert np.max(np.abs(np.diff(lam2))) < 1e-4  # no step at the threshold


# -- reaching, limits ------------------------------------------------------------------------


@pytest.mark.parametrize("compiled", [False, True])
def test_reaches_a_reachable_pose(arm, compiled):
    ik = _ik(arm)
    q = arm.q0.copy()
    x0, R0 = ik.pose(q)
    xt, Rt = x0 + [0.05, -0.04, 0.03], exp3([0.1, -0.15, 0.2]) @ R0
    errors = []
    for _ in range(200):
        if compiled:
            q, ok, _ = _compiled_step(arm, ik, q, xt, Rt)
        else:
            q = ik.step(q, xt, Rt).q
        x, R = ik.pose(q)
        errors.append(np.linalg.norm(pose_error(xt, Rt, x, R)))
    assert errors[-1] < 1e-12
    # velocity-limited at first, then Gauss-Newton: the error never grows
    assert all(b <= a + 1e-15 for a, b in zip(errors, errors[1:]))


def test_position_limits_hold_and_the_other_joints_take_over(arm):
    q = arm.q0.copy()
    ik = _ik(arm)
    x0, R0 = ik.pose(q)
    xt, Rt = x0 + [0.0, 0.08, 0.0], R0  # mostly a base rotation
    free = ik
    limited = _ik(arm)
    limited.lower = ik.lower.copy()
    limited.upper = ik.upper.copy()
    limited.upper[0] = q[0] + 0.02  # the base may turn 0.02 rad only
    qf, ql = q.copy(), q.copy()
    hit = False
    for _ in range(400):
        qf = free.step(qf, xt, Rt).q
        st = limited.step(ql, xt, Rt)
        ql = st.q
        hit |= bool(st.at_limit[0])
        assert ql[0] <= limited.upper[0] + 1e-15
        assert np.all(ql >= limited.lower) and np.all(ql <= limited.upper)
    assert hit
    x, R = ik.pose(ql)
    # the other joints re-solve the rest: better than the free solution with joint 1 clipped
    clipped = qf.copy()
    clipped[0] = limited.upper[0]
    xc, Rc = ik.pose(clipped)
    assert np.linalg.norm(pose_error(xt, Rt, x, R)) < 0.7 * np.linalg.norm(
        pose_error(xt, Rt, xc, Rc))
    assert np.linalg.norm(xt - x) < np.linalg.norm(xt - x0)
    assert abs(qf[0] - q[0]) > 0.05  # without the limit the base would have turned further


def test_velocity_limit_scales_the_whole_step(arm):
    ik = _ik(arm)
    fast = _ik(arm, velocity_scale=1e6)
    q = arm.q0.copy()
    x0, R0 = ik.pose(q)
    xt, Rt = x0 + [0.1, 0.05, -0.05], exp3([0.2, 0.0, 0.1]) @ R0
    st, free = ik.step(q, xt, Rt), fast.step(q, xt, Rt)
    dq, dq_free = st.q - q, free.q - q
    assert st.velocity_scaled and not free.velocity_scaled
    assert np.all(np.abs(dq) <= ik.velocity_limit * ik.dt * (1 + 1e-12))
    assert np.max(np.abs(dq) / (ik.velocity_limit * ik.dt)) == pytest.approx(1.0)
    cos = dq @ dq_free / (np.linalg.norm(dq) * np.linalg.norm(dq_free))
    assert cos == pytest.approx(1.0, abs=1e-12)  # same direction
    assert not st.reachable


# -- the singular pass and the unreachable pose ----------------------------------------------


def _wrist_pass(arm, params: IKParams, compiled: bool, n: int = 1000):
    """Carry the tool along the straight line (and slerp) from q5 = +0.3 to q5 = −0.3.

    Smooth timing (5th-order s(t)), so a smooth IK gives smooth q_d; the line passes by the
    wrist singularity q5 = 0 of the UR5.
    """
    ik = DifferentialIK(arm.model, arm.tool_frame_id, 1e-3, params)
    qa, qb = arm.q0.copy(), arm.q0.copy()
    qa[4], qb[4] = 0.3, -0.3
    xa, Ra = ik.pose(qa)
    xb, Rb = ik.pose(qb)
    w = pin.log3(Rb @ Ra.T)
    q = qa.copy()
    qs, scaled = [q.copy()], 0
    for k in range(1, n + 200):
        u = min(k / n, 1.0)
        s = u**3 * (10 - 15 * u + 6 * u * u)
        xt, Rt = xa + s * (xb - xa), pin.exp3(s * w) @ Ra
        if compiled:
            q, _, TS = _compiled_step(arm, ik, q, xt, Rt)
            scaled += TS[25] == 1.0
        else:
            st = ik.step(q, xt, Rt)
            q, scaled = st.q, scaled + st.velocity_scaled
        qs.append(q.copy())
    qs = np.array(qs)
    x, R = ik.pose(q)
    end = np.linalg.norm(pose_error(xb, Rb, x, R))
    return qs, scaled, end


@pytest.mark.parametrize("compiled", [False, True])
def test_passes_the_wrist_singularity_without_a_jump(arm, compiled):
    qs, scaled, end = _wrist_pass(arm, IKParams(), compiled)
    dq = np.diff(qs, axis=0)
    assert np.min(np.abs(qs[:, 4])) < 0.01  # it does pass by q5 = 0
    assert scaled == 0  # never needed more than the joint velocity limits
    assert np.max(np.abs(dq)) < 0.6 * 3.15e-3  # well within the velocity limit
    # no kink: |q̈_d| < 100 rad/s² (undamped, or damped too little: > 1000 rad/s²)
    assert np.max(np.abs(np.diff(dq, axis=0))) < 1e-4
    assert end < 1e-9  # and it arrives


def test_without_damping_the_same_pass_jumps(arm):
    """The test above can fail: the undamped pseudo-inverse flips the wrist."""
    qs, scaled, end = _wrist_pass(arm, IKParams(damping=0.0), compiled=False)
    dq = np.diff(qs, axis=0)
    assert scaled > 100 or np.max(np.abs(np.diff(dq, axis=0))) > 1e-3 or end > 1e-3


@pytest.mark.parametrize("compiled", [False, True])
def test_unreachable_pose_stops_at_the_best_reachable_one(arm, compiled):
    ik = _ik(arm)
    q = arm.q0.copy()
    x0, R0 = ik.pose(q)
    direction = np.array([1.0, 0.3, 0.4]) / np.linalg.norm([1.0, 0.3, 0.4])
    xt = x0 + 1.5 * direction  # the UR5 reaches ~0.85 m
    qs = []
    for _ in range(4000):
        if compiled:
            q, ok, _ = _compiled_step(arm, ik, q, xt, R0)
        else:
            st = ik.step(q, xt, R0)
            q, ok = st.q, st.reachable
        assert not ok
        qs.append(q.copy())
    qs = np.array(qs)
    assert np.all(np.isfinite(qs))
    assert np.max(np.abs(qs[-500:] - qs[-1])) < 1e-6  # settled: no drift, no runaway
    x, _ = ik.pose(q)
    d_final = np.linalg.norm(xt - x)
    d_start = np.linalg.norm(xt - x0)
    assert abs(q[2]) < 1e-6  # the elbow straight: as far as it reaches toward the target
    assert d_final < d_start - 0.2
    dists = [np.linalg.norm(xt - ik.pose(qq)[0]) for qq in qs[::200]]
    assert min(dists) > d_final - 1e-3  # and did not overshoot and come back


def test_bad_ik_parameters_name_the_field():
    with pytest.raises(IKParamError, match="singular_threshold"):
        IKParams(singular_threshold=0.0)
    with pytest.raises(IKParamError, match="damping"):
        IKParams(damping=-1.0)
    with pytest.raises(IKParamError, match="hold_rotation"):
        dataclasses.replace(IKParams(), hold_rotation=float("nan"))


# -- pink as a reference ------------------------------------------------------------------------


def test_one_step_matches_pink(arm):
    """pink (QP differential IK on pinocchio) and this DLS give the same step and endpoint."""
    pink = pytest.importorskip("pink")
    from pink.tasks import FrameTask

    ik = _ik(arm, velocity_scale=1e3)  # no velocity limit: compare the unconstrained steps
    model, data = arm.model, arm.model.createData()
    for _ in range(5):
        q = arm.q0 + RNG.uniform(-0.3, 0.3, arm.nv)
        x, R = ik.pose(q)
        xt, Rt = x + RNG.normal(size=3) * 1e-3, exp3(RNG.normal(size=3) * 1e-3) @ R
        task = FrameTask(arm.tool_frame, position_cost=1.0, orientation_cost=1.0)
        task.set_target(pin.SE3(Rt, xt))

        def pink_step(q):
            # dt = 1 s: pink's velocity is the step, and its default velocity limits
            # (3.15 rad/s) do not bind
            conf = pink.Configuration(model, data, q)
            return pink.solve_ik(conf, [task], 1.0, solver="quadprog", damping=1e-12)

        dq_pink = pink_step(q)
        dq = ik.step(q, xt, Rt).q - q
        # pink's error is the local log6 of the SE(3) error, ours is world [Δx; log3]: the
        # steps agree to first order in the (1 mm, 1 mrad) offset
        assert np.linalg.norm(dq - dq_pink) < 1e-2 * np.linalg.norm(dq)
        # iterated, both land on the same configuration
        qp, qo = q.copy(), q.copy()
        for _ in range(20):
            qp = qp + pink_step(qp)
            qo = ik.step(qo, xt, Rt).q
        np.testing.assert_allclose(qo, qp, atol=1e-9)


def test_hold_pose_shortens_each_part_to_its_tolerance():
    """Where a held object goes: a part of the pose error within its tolerance is left as
    it is (the target itself, exactly); a longer one is shortened to the tolerance with its
    direction kept, about the reached pose."""
    x, R = np.array([0.3, -0.1, 0.4]), exp3(np.array([0.2, -0.4, 0.1]))
    # both within: the target, unchanged
    x_t, R_t = x + [4e-4, 0.0, -3e-4], exp3(np.array([0.0, 0.004, 0.0])) @ R
    x_h, R_h = hold_pose(x_t, R_t, x, R, 1e-3, 1e-2)
    np.testing.assert_array_equal(x_h, x_t)
    np.testing.assert_array_equal(R_h, R_t)
    # both beyond: on the tolerance spheres, pointing at the target
    d, w = np.array([0.03, -0.04, 0.0]), np.array([0.1, 0.0, -0.2])
    x_h, R_h = hold_pose(x + d, exp3(w) @ R, x, R, 1e-3, 1e-2)
    np.testing.assert_allclose(x_h - x, d / np.linalg.norm(d) * 1e-3, rtol=0, atol=1e-15)
    np.testing.assert_allclose(log3(R_h @ R.T), w / np.linalg.norm(w) * 1e-2, rtol=0,
                               atol=1e-12)
    # one of each: the translation shortened, the rotation left at the target
    R_t = exp3(np.array([0.0, 0.0, 0.005])) @ R
    x_h, R_h = hold_pose(x + d, R_t, x, R, 1e-3, 1e-2)
    np.testing.assert_allclose(np.linalg.norm(x_h - x), 1e-3, rtol=1e-12)
    np.testing.assert_array_equal(R_h, R_t)
