"""Task-space lanes (app.run.task_space): the compiled sample equals the reference objects;
straight drags, the unreachable hold, live parameters."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from app.experiments.exp4 import exp4_setup
from app.run import joint_servo_kernel as ak
from app.run import task_kernel as tk
from app.run.arm_lanes import ArmLane, make_arm_lane, run_arm
from app.run.task_space import TaskObject, TaskSpaceLane, make_task_lane, orientation_drift
from controllers import Admittance, CartesianAdmittance, Gains

pytestmark = pytest.mark.skipif(not tk.AVAILABLE, reason="numba is not installed")


@pytest.fixture(scope="module")
def setup():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return exp4_setup()


def _lane(setup, variant="psmc2+aff", obj=None, backend=None, **kw):
    return make_task_lane(variant, setup.gains, obj, arm_params=setup.arm_params,
                          hand=setup.hand, backend=backend, **kw)


class _Pull:
    """Hand target moving from the start tool point along ``d`` over ``ramp`` seconds."""

    def __init__(self, x0, d, ramp=0.3):
        self.x0, self.d, self.ramp = np.asarray(x0), np.asarray(d), ramp

    def target(self, t):
        return self.x0 + self.d * min(1.0, t / self.ramp)


@pytest.mark.parametrize("variant", ["psmc2+aff", "psmc+aff", "spid+aff"])
@pytest.mark.parametrize("obj", [None, TaskObject(2.0, 2.0, 0.5, 0.5, (0.0, 0.05, 0.1))])
def test_compiled_lane_equals_reference(setup, variant, obj):
    """Saturating pull, light object with a grasp offset (torque) or the default one."""
    traces = []
    for backend in ("numba", "numpy"):
        lane = _lane(setup, variant, obj, backend=backend)
        lane.reset()
        motion = _Pull(lane.plant.tool_position(), [0.08, -0.05, 0.04])
        (tr,) = run_arm([lane], 0.8, hand_motion=motion)
        traces.append((tr, lane))
    (a, la), (b, lb) = traces
    assert la._fused and not lb._fused
    for name in ("p", "p_d", "f", "f_d"):
        np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=0, atol=1e-8)
    np.testing.assert_allclose(a.tau, b.tau, rtol=0, atol=1e-5)  # τ = K e with K ~ 1e5
    assert la.hold_count == lb.hold_count
    xa, Ra = la.object_pose()
    xb, Rb = lb.object_pose()
    np.testing.assert_allclose(xa, xb, atol=1e-8)
    np.testing.assert_allclose(Ra, Rb, atol=1e-8)
    assert a.saturated.any()  # the comparison covers saturated samples
    if obj is not None:
        assert np.linalg.norm(la.admittance.w_d) > 0 or la.hold_count > 0  # torque acted


def test_at_rest_nothing_moves(setup):
    lane = _lane(setup)
    lane.reset()
    q0 = lane.plant.q.copy()
    (tr,) = run_arm([lane], 0.3)
    assert np.array_equal(tr.p_d, np.broadcast_to(q0, tr.p_d.shape))
    assert np.all(tr.tau == 0.0) and lane.hold_count == 0


def test_object_follows_40_while_reachable(setup):
    """While not held, the lane's object is a CartesianAdmittance stepped on the force the
    lane read (the sensor's 3-D force)."""
    lane = _lane(setup, obj=TaskObject(40.0, 200.0, 0.4, 2.0))
    lane.reset()
    arm = lane.plant
    ref = CartesianAdmittance(40.0, 200.0, 0.4, 2.0)
    x0, R0 = lane.object_pose()
    ref.reset(x0, R0)
    motion = _Pull(arm.tool_position(), [0.05, 0.0, 0.0])
    for k in range(600):
        arm.hand_target = motion.target(k * 1e-3)
        f = arm.f_sensor.copy()
        lane.step(k * 1e-3)
        ref.step(f)
        assert not lane.held
        x, R = lane.object_pose()
        np.testing.assert_allclose(x, ref.x_d, atol=1e-12)
        np.testing.assert_allclose(R, ref.R_d, atol=1e-12)
    assert np.linalg.norm(x - x0) > 0.01


@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_a_drag_along_x_moves_the_tool_along_x(setup, backend):
    lane = _lane(setup, backend=backend)
    lane.reset()
    x0 = lane.plant.tool_position()
    (tr,) = run_arm([lane], 2.5, hand_motion=_Pull(x0, [0.1, 0.0, 0.0], ramp=1e-3))
    x = tr.extra["x"] - x0
    travel = x[-1, 0]
    assert travel == pytest.approx(0.1, abs=0.005)
    assert np.max(np.linalg.norm(x[:, 1:], axis=1)) <= 0.1 * travel
    drift = orientation_drift(lane.plant, None, tr.p)
    assert np.max(drift) < 0.05  # the object keeps its orientation; the tool nearly does


def test_joint_space_lane_bends_the_same_drag(setup):
    """The reason for task space: the joint-space object swings the tool off the line."""
    lane = make_arm_lane("psmc2+aff", setup.gains, setup.virtual_object,
                         arm_params=setup.arm_params, hand=setup.hand)
    lane.reset()
    x0 = lane.plant.tool_position()
    (tr,) = run_arm([lane], 2.5, hand_motion=_Pull(x0, [0.1, 0.0, 0.0], ramp=1e-3))
    x = tr.extra["x"] - x0
    assert np.max(np.linalg.norm(x[:, 1:], axis=1)) > 0.1 * abs(x[-1, 0])


@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_unreachable_pull_holds_the_object(setup, backend):
    """The hand pulls 1.5 m away: the object stays at the reach (no drift, no runaway) and
    comes back at once when the pull reverses (no wind-up)."""
    lane = _lane(setup, obj=TaskObject(5.0, 50.0, 0.4, 2.0), backend=backend)
    lane.reset()
    arm = lane.plant
    x0 = arm.tool_position()
    out = np.array([1.0, 0.2, 0.3]) / np.linalg.norm([1.0, 0.2, 0.3])
    ik = lane.ik
    far = []
    for k in range(4000):
        arm.hand_target = x0 + 1.5 * out
        lane.step(k * 1e-3)
        x_d, R_d = lane.object_pose()
        xq, Rq = ik.pose(lane.q_d)
        # never further from what q_d reaches than one hold tolerance plus one sample
        assert np.linalg.norm(x_d - xq) < 2e-3
        if k >= 3000:
            far.append(x_d.copy())
    assert lane.hold_count > 1000
    # held quietly: no joint saturated over the last second of the pull (when the hold
    # snapped the object onto the reached pose it toggled every few samples, and the
    # acceleration feedforward turned each kink in q_d into ±F on joints 1-4)
    assert not lane.last.saturated.any(), lane.last.saturated
    far = np.array(far)
    assert np.all(np.isfinite(far))
    # it may slide along the boundary toward the pull, but it does not leave the reach
    # (the UR5 reaches < 0.95 m from its shoulder) or creep toward the hand
    shoulder = np.array([0.0, 0.0, 0.089])
    assert np.max(np.linalg.norm(far - shoulder, axis=1)) < 0.95
    gap = np.linalg.norm(x0 + 1.5 * out - far, axis=1)
    assert np.max(gap) - np.min(gap) < 0.01
    reach = np.linalg.norm(far[-1] - x0)
    assert 0.1 < reach < 0.6
    # pull back toward the start: nothing wound up, so the object turns around at once
    # (slowly at first: out of the stretched, singular arm the damped IK bends the elbow;
    # about 1 cm in the first second, then it comes away)
    d_before = far[-1] @ out
    back = []
    for k in range(4000, 6000):
        arm.hand_target = x0
        lane.step(k * 1e-3)
        back.append(lane.object_pose()[0] @ out)
    assert back[20] < back[0] < d_before + 1e-3
    assert back[500] < d_before - 0.005
    assert min(back) < d_before - 0.1
    assert np.all(np.isfinite(arm.q))


def test_live_parameters_are_picked_up(setup):
    lane = _lane(setup)
    lane.reset()
    arm = lane.plant
    x0 = arm.tool_position()
    lane.admittance.set_params(400.0, 2000.0, 0.4, 2.0)  # ten times heavier and stiffer
    for k in range(300):
        arm.hand_target = x0 + [0.1, 0.0, 0.0]
        lane.step(k * 1e-3)
    slow = lane.object_pose()[0][0] - x0[0]
    lane2 = _lane(setup)
    lane2.reset()
    for k in range(300):
        lane2.plant.hand_target = x0 + [0.1, 0.0, 0.0]
        lane2.step(k * 1e-3)
    fast = lane2.object_pose()[0][0] - x0[0]
    assert 0 < slow < 0.2 * fast
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        lane.servo.gains = Gains(K=1.0, B=1.0, L=0.0, M=0.0, H=0.2, J=0.0, F=1e-3)
    s = lane.step(0.3)
    assert np.all(np.abs(s.tau) <= 1e-3 * (1 + 1e-12))


def test_task_lane_is_an_arm_lane_and_refuses_a_joint_object(setup):
    lane = _lane(setup)
    assert isinstance(lane, ArmLane) and isinstance(lane, TaskSpaceLane)

    with pytest.raises(TypeError, match="CartesianAdmittance"):
        TaskSpaceLane("x", lane.servo, Admittance(1.0, 1.0, 1e-3, 6), lane.plant)


def test_task_lane_sample_is_task_lane_step_on_the_lane_buffers(setup):
    """app.run.task_kernel.task_lane_sample (what TaskSpaceLane.step calls, on the lane's
    three buffers) gives, bit for bit, what task_lane_step gives on the same state and
    inputs passed as separate arrays; the state is updated in place."""
    lane = _lane(setup)
    lane.reset()
    arm = lane.plant
    arm.hand_target = arm.tool_position() + np.array([0.06, -0.04, 0.03])
    for k in range(200):  # into the drag: the object moving, joints saturating
        lane.step(k * 1e-3)
    assert np.linalg.norm(lane.admittance.v_d) > 1e-3  # the object is moving
    lay = ak.arm_layout(arm.nv, arm.dof, arm.buffers.KIN.shape[0], arm.buffers.EP.size)
    tl = tk.task_layout(arm.nv)
    A, C, T = lane.A.copy(), lane.kernel.C.copy(), lane.T.copy()

    def view(buf, layout, name):
        o, shape = layout[name]
        return buf[o : o + int(np.prod(shape))].reshape(shape)

    a = {n: view(A, lay, n).copy() for n in ("PP", "X", "JF", "EP", "OB", "KIN", "FP")}
    t = {n: view(T, tl, n).copy() for n in tk.TASK_SECTIONS}
    rng = np.random.default_rng(11)
    M = arm.mass_matrix() + np.diag(np.full(arm.nv, 0.5))
    nle = rng.normal(size=arm.nv)
    tgt = np.ascontiguousarray(arm.hand_target, dtype=float)
    out = np.empty((8, arm.dof))
    status = tk.task_lane_sample(C, T, A, M, nle, tgt, True, out)
    CP = lane.kernel.C[: ak.N_CP].copy()
    CS = lane.kernel.C[ak.N_CP : ak.N_CP + ak.N_CS].copy()
    out2, sat2 = np.empty((7, arm.dof)), np.empty(arm.dof, bool)
    X = a["X"]
    Xn, OBn, JFn = np.empty_like(X), np.empty((6, 3)), np.empty_like(a["JF"])
    J = np.empty((3, arm.nv))
    a["EP"][19] = 1.0
    status2 = tk.task_lane_step(CP, CS, t["TP"], t["JL"], t["TS"], t["QD"], t["PQ"], t["JQ"],
                                t["WD"], out2, sat2, a["PP"], X, Xn, M, nle, a["JF"], a["OB"],
                                a["KIN"], a["FP"], tgt, a["EP"], OBn, JFn, J)
    assert status == status2
    np.testing.assert_array_equal(out[:7], out2)
    np.testing.assert_array_equal(out[7] != 0.0, sat2)
    np.testing.assert_array_equal(view(A, lay, "X"), Xn)  # the new state, in place
    np.testing.assert_array_equal(view(A, lay, "OB"), OBn)
    np.testing.assert_array_equal(view(A, lay, "JF"), JFn)
    np.testing.assert_array_equal(view(A, lay, "J"), J)
    np.testing.assert_array_equal(C[ak.N_CP : ak.N_CP + ak.N_CS], CS)
    for name in ("TS", "QD", "PQ", "JQ"):
        np.testing.assert_array_equal(view(T, tl, name), t[name], err_msg=name)


def test_ik_and_grasp_changes_reach_the_compiled_lane(setup):
    """TP / JL are rebuilt when the IK's parameters, limits or the grasp offset are
    replaced (the lane keeps the objects they were made from, not their ids)."""
    import dataclasses

    lane = _lane(setup)
    lane.reset()
    lane.step(0.0)
    assert lane.TP[13] == lane.ik.params.damping
    lane.ik.params = dataclasses.replace(lane.ik.params, damping=0.123)
    lane.ik.upper = lane.ik.upper.copy() - 0.01
    lane.grasp_offset = np.array([0.0, 0.01, 0.02])
    lane.step(1e-3)
    assert lane.TP[13] == 0.123
    np.testing.assert_array_equal(lane.JL[1], lane.ik.upper)
    np.testing.assert_array_equal(lane.TP[17:20], [0.0, 0.01, 0.02])
