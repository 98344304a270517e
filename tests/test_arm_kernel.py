"""The numba kernels (plants.arm_physics, app.run.joint_servo_kernel) against the numpy reference
path and the modular servo / admittance objects: same traces (≤ 1e-9 relative) through saturation,
stick-slip friction, contact, soft limits, live parameter changes and a servo swapped in live."""

from __future__ import annotations

import numpy as np
import pytest
from friction_util import box_qp_reference, random_box_qp
from run_util import Drag, kernel_and_plain_lanes, run_dragged

from app.run import joint_servo_kernel as lane_kernel
from app.run.arm_lanes import limit_virtual_object, make_arm_lane, run_arm
from controllers import Gains, make_controller
from plants import arm_physics
from plants.arm import Arm, ArmParams
from plants.arm import solve_friction as solve_friction_numpy
from plants.hand import HandParams
from plants.sensor import SensorParams
from plants.task_env import PlaneWall, Pole

pytestmark = pytest.mark.skipif(not arm_physics.AVAILABLE, reason="numba is not installed")

GAINS = Gains(K=np.full(6, 5000.0), B=np.full(6, 50.0), L=np.full(6, 1000.0), M=1.0,
              H=0.2, J=0.01, F=np.array([5.0, 5.0, 3.0, 2.0, 2.0, 2.0]))
SIGNALS = ("p", "p_d", "tau", "f", "sigma")
EXTRA = ("x", "xdot", "f_sensor")


def close(a, b, name, rel=1e-9):
    """|a − b| ≤ rel · max|b| (relative to the signal's range) and the same shape."""
    a, b = np.asarray(a), np.asarray(b)
    assert a.shape == b.shape, name
    scale = max(np.abs(b).max(), 1e-300)
    err = np.abs(a - b).max() / scale
    assert err <= rel, f"{name}: relative difference {err:.3g} > {rel:g}"


def both_backends(variant="psmc2+aff", duration=0.4, motion_velocity=(0.0, 0.1, 0.05), **kw):
    traces = {}
    for backend in ("numba", "numpy"):
        lane = make_arm_lane(variant, GAINS, (0.5, 0.5), backend=backend, **kw)
        assert lane.plant.backend == backend
        motion = Drag(lane.plant.tool_position(), motion_velocity)
        traces[backend] = run_arm([lane], duration, hand_motion=motion)[0]
    return traces["numba"], traces["numpy"]


@pytest.mark.parametrize("variant", ["psmc2+aff", "psmc+aff", "spid+aff"])
def test_numba_equals_numpy_through_saturation(variant):
    a, b = both_backends(variant)
    assert a.saturated.any() and (~a.saturated).any()
    np.testing.assert_array_equal(a.saturated, b.saturated)
    for name in SIGNALS:
        close(getattr(a, name), getattr(b, name), name)
    for name in EXTRA:
        close(a.extra[name], b.extra[name], name)


def test_numba_equals_numpy_with_wall_pole_rubber_sensor_and_base_joint():
    x0 = Arm().tool_position()
    wall = PlaneWall(point=tuple(x0 + [0.0, 0.03, 0.0]), normal=(0.0, -1.0, 0.0),
                     stiffness=5e3, damping=20.0)
    a, b = both_backends(environment=wall)
    assert np.abs(a.extra["f_sensor"]).max() > 5.0
    for name in SIGNALS:
        close(getattr(a, name), getattr(b, name), name)
    close(a.extra["f_sensor"], b.extra["f_sensor"], "f_sensor (wall)")
    pole = Pole(center=(x0[0], x0[1] + 0.05), radius=0.02, tool_radius=0.01, law="rubber")
    a, b = both_backends(environment=pole, sensor=SensorParams(noise_std=0.3, cutoff_hz=50.0))
    for name in SIGNALS:
        close(getattr(a, name), getattr(b, name), name)
    close(a.extra["f_sensor"], b.extra["f_sensor"], "f_sensor (pole, noisy sensor)")
    gains1 = Gains(K=2000.0, B=40.0, L=500.0, M=2.0, H=0.2, J=0.01, F=4.0)
    out = {}
    for backend in ("numba", "numpy"):
        lane = make_arm_lane("psmc2+aff", gains1, (1.0, 1.0), backend=backend,
                             arm_params=ArmParams(mode="base_joint", gravity="uncompensated"))
        out[backend] = run_arm([lane], 0.5, hand_motion=Drag(lane.plant.tool_position()))[0]
        assert np.array_equal(lane.plant.q[1:], lane.plant.q0[1:])
    for name in SIGNALS:
        close(getattr(out["numba"], name), getattr(out["numpy"], name), name + " (base joint)")


def test_numba_equals_numpy_for_the_bare_plant():
    """Arm.step alone: friction stick-slip with coupling, soft limit, gravity, substeps."""
    for params, v0 in [
        (ArmParams(gravity="zero"), [1.0, -0.8, -0.6, 2.0, -2.0, 3.0]),
        (ArmParams(coulomb=(2.0, 60.0, 1.0, 1.0, 1.0, 1.0), gravity="uncompensated"), None),
        (ArmParams(gravity="zero", coulomb=0.0, substeps=3), [0.0, 0.0, 3.0, 0.0, 0.0, 0.0]),
    ]:
        arms = [Arm(params, backend=b) for b in ("numba", "numpy")]
        tau = np.array([12.0, 0.0, 6.0, 0.0, 0.0, 0.0])
        for arm in arms:
            arm.reset(v0=v0)
        for k in range(400):
            for arm in arms:
                arm.step(tau if k < 200 else -tau)
            close(arms[0].v, arms[1].v, f"v at step {k}", rel=1e-9)
        close(arms[0].q, arms[1].q, "q")
        close(arms[0].lam, arms[1].lam, "lam", rel=1e-8)
        assert np.array_equal(arms[0].v == 0.0, arms[1].v == 0.0)  # the same joints stick


def test_stuck_joints_stay_exactly_still_in_the_kernel():
    arm = Arm(ArmParams(coulomb=(2.0, 60.0, 1.0, 1.0, 1.0, 1.0), gravity="zero"),
              backend="numba")
    q2 = arm.q[1]
    for _ in range(500):
        arm.step(np.array([12.0, 0.0, 6.0, 0.0, 0.0, 0.0]))
    assert arm.q[1] == q2 and arm.v[1] == 0.0 and arm.v[0] > 0.5


@pytest.mark.parametrize("backend", ["numba", "numpy"])
@pytest.mark.parametrize("variant", ["psmc2+aff", "psmc", "spid+aff"])
def test_kernel_equals_the_modular_servo_and_admittance(backend, variant):
    """ArmLane (numba: one compiled call per sample) gives the traces of app.run.loop.run on a
    plain Lane (controllers' servo.step and Admittance.step on the same kind of arm)."""
    fused, plain = kernel_and_plain_lanes(variant, GAINS, backend=backend)
    a, b = run_dragged(fused, plain, 0.4)
    for name in SIGNALS:
        close(getattr(a, name), getattr(b, name), name, rel=1e-8)
    assert a.saturated.any() and (~a.saturated).any()


@pytest.mark.parametrize("backend", ["numba", "numpy"])
@pytest.mark.parametrize("variant", ["psmc2+aff", "spid+aff"])
def test_kernel_virtual_object_limits_equal_the_modular_admittance(backend, variant):
    """The limits on the virtual object's state (controllers.admittance) in the compiled
    copy and the numpy path give the modular Admittance.step's traces, through clamping at
    both position limits and at the speed limit."""
    fused, plain = kernel_and_plain_lanes(variant, GAINS, backend=backend)
    q0 = fused.plant.position()
    lower, upper = q0 - 0.04, q0 + 0.04
    for lane in (fused, plain):
        lane.admittance.set_limits(lower, upper, np.full(6, 0.3))
    a, b = run_dragged(fused, plain, 0.6, (0.0, 0.3, 0.15))
    for name in SIGNALS:
        close(getattr(a, name), getattr(b, name), name, rel=1e-8)
    assert (a.p_d == upper).any() and (a.p_d == lower).any()  # clamped on both sides
    assert np.all(a.p_d <= upper) and np.all(a.p_d >= lower)
    speed = np.abs(np.diff(a.p_d, axis=0)) / 1e-3
    assert speed.max() <= 0.3 + 1e-9 and speed.max() > 0.29  # the speed limit acted too


def test_arm_lanes_give_the_virtual_object_the_urdf_limits():
    lane = make_arm_lane("psmc2+aff", GAINS, (0.5, 0.5))
    lane.reset()
    lo, hi, vm = lane.admittance.limits
    np.testing.assert_array_equal(lo, lane.plant.lower)
    np.testing.assert_array_equal(hi, lane.plant.upper)
    np.testing.assert_array_equal(vm, lane.plant.model.velocityLimit)
    paper = make_arm_lane("psmc2+aff", GAINS, (0.5, 0.5), urdf_limits=False)
    paper.reset()
    assert not paper.admittance.has_position_limits and not paper.admittance.has_speed_limit


@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_live_changes_take_effect_next_step(backend):
    """Gains, virtual object, hand parameters, environment and the servo object itself,
    changed between samples, act from the next sample exactly as on the modular lane."""
    fused, plain = kernel_and_plain_lanes("psmc2+aff", GAINS, backend=backend)
    for lane in (fused, plain):
        lane.reset()
        lane.plant.hand_target = lane.plant.tool_position() + np.array([0.0, 0.05, 0.0])
    limit_virtual_object(plain.admittance, plain.plant)  # what ArmLane.reset does
    x0 = fused.plant.tool_position()
    taus, f_env = [], []
    for k in range(400):
        for lane in (fused, plain):
            if k == 100:
                lane.servo.gains = GAINS.replace(F=np.full(6, 1.0), K=np.full(6, 8000.0))
                lane.admittance.set_params(np.full(6, 0.2), 2.0)
            if k == 150:
                lane.plant.set_hand(3000.0, 10.0, 40.0)
            if k == 200:
                lane.plant.environment = PlaneWall(point=tuple(x0 + [0.0, 0.02, 0.0]),
                                                   normal=(0.0, -1.0, 0.0), stiffness=4e3)
            if k == 250:  # what Simulation.set_variant does
                servo = make_controller("spid+aff", lane.servo.gains, 1e-3, 6)
                servo.reset(lane.admittance.p_d.copy(), lane.plant.position())
                lane.servo = servo
        sa, sb = fused.step(k * 1e-3), plain.step(k * 1e-3)
        close(sa.tau, sb.tau, f"tau at {k}", rel=1e-8)
        close(sa.p_d, sb.p_d, f"p_d at {k}", rel=1e-8)
        taus.append(sa.tau)
        f_env.append(np.linalg.norm(fused.plant.f_env))
    taus = np.array(taus)
    assert np.abs(taus[100:]).max() <= 1.0  # the new bound holds from the next sample
    assert np.abs(taus[99]).max() > 1.0
    assert np.linalg.norm(fused.plant.f_hand) <= 40.0 + 1e-9
    assert max(f_env[:200]) == 0.0 and max(f_env[200:]) > 1.0  # the wall swapped in is felt
    assert type(fused.kernel.servo).__name__ == "SPID"


@pytest.mark.parametrize("seed", range(12))
def test_kernel_friction_solver_matches_numpy_and_the_qp(seed):
    """Random SPD W, cold start: the compiled solver gives the numpy solver's λ, and both
    solve the dual box QP (scipy reference)."""
    rng = np.random.default_rng(100 + seed)
    W, u, c = random_box_qp(rng)
    n = len(u)
    v_ref, lam_ref = solve_friction_numpy(W, u, c)
    v, lam = np.empty(n), np.empty(n)
    arm_physics.solve_friction(W, np.linalg.inv(W), u, c, np.zeros(n, bool), np.sign(u), False,
                              np.zeros(n), v, lam)
    np.testing.assert_allclose(lam, lam_ref, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(v, u - W @ lam, atol=1e-12)
    np.testing.assert_array_equal(v == 0.0, v_ref == 0.0)
    np.testing.assert_allclose(lam, box_qp_reference(W, u, c), atol=1e-5)


def test_state_attributes_are_fresh_each_step_and_faults_are_seen():
    arm = Arm(hand=None)
    arm.hand_target = arm.tool_position() + np.array([0.0, 0.05, 0.0])
    q, f = arm.q, arm.f_sensor
    q_copy, f_copy = q.copy(), f.copy()
    for _ in range(20):
        arm.step(np.zeros(6))
    assert np.array_equal(q, q_copy) and np.array_equal(f, f_copy)  # old references intact
    assert not np.array_equal(arm.q, q_copy)
    assert arm.is_finite()
    arm.v = np.full(6, np.inf)  # fault injection, as the server's tests do
    assert not arm.is_finite()
    with pytest.raises(ValueError, match="hand_target"):
        arm.hand_target = np.zeros(2)
        arm.step(np.zeros(6))


def test_hand_params_validated_by_set_hand():
    arm = Arm()
    with pytest.raises(ValueError, match="stiffness"):
        arm.set_hand(-1.0, 1.0, 10.0)
    arm.set_hand(10.0, 1.0, 5.0)
    assert arm.hand.params == HandParams(10.0, 1.0, 5.0)


def test_warm_up_compiles_every_signature_the_arm_uses():
    """After warm_up, stepping never compiles again: no entry point gains a signature,
    whatever path the lane takes (fused, substeps, noisy sensor, base joint, pole)."""
    fns = (lane_kernel.lane_step_fk, lane_kernel.lane_step, arm_physics.dynamics_into,
           arm_physics.observe_fk, arm_physics.observe_into, lane_kernel.control_into)
    lane_kernel.warm_up()
    before = {fn.__name__: list(fn.signatures) for fn in fns}
    assert all(before.values())
    lanes = [make_arm_lane("psmc2+aff", GAINS, (0.5, 0.5)),
             make_arm_lane("spid+aff", GAINS, (0.5, 0.5), arm_params=ArmParams(substeps=2),
                           sensor=SensorParams(noise_std=0.1, cutoff_hz=30.0),
                           environment=Pole(center=(0.0, 0.0)))]
    run_arm(lanes, 0.05, hand_motion=Drag(lanes[0].plant.tool_position()))
    base = Arm(ArmParams(mode="base_joint"))
    base.step(np.array([1.0]))
    assert {fn.__name__: list(fn.signatures) for fn in fns} == before


@pytest.mark.parametrize("robot", ["ur5", "panda", "ur10"])
def test_kernel_kinematics_equal_pinocchio(robot):
    """tool_kinematics (the kernel's forward kinematics) gives pinocchio's frame placement
    and LOCAL_WORLD_ALIGNED Jacobian at random configurations."""
    import pinocchio as pin

    arm = Arm(ArmParams(robot=robot))
    m, d, fid = arm.model, arm.model.createData(), arm.tool_frame_id
    KIN, FP = arm_physics.kinematic_chain(m, fid)
    rng = np.random.default_rng(7)
    for _ in range(20):
        q = rng.uniform(-3.0, 3.0, m.nq)
        J_ref = pin.computeFrameJacobian(m, d, q, fid, pin.LOCAL_WORLD_ALIGNED)[:3]
        J, x = np.empty((3, m.nv)), np.empty(3)
        arm_physics.tool_kinematics(KIN, FP, q, J, x)
        np.testing.assert_allclose(x, d.oMf[fid].translation, rtol=0, atol=1e-14)
        np.testing.assert_allclose(J, J_ref, rtol=0, atol=1e-14)


# ------------------------------------------------------------- one call on preallocated buffers


def _dragged_lane(variant="psmc2+aff"):
    lane = make_arm_lane(variant, GAINS, (0.5, 0.5))
    lane.reset()
    lane.plant.hand_target = lane.plant.tool_position() + np.array([0.0, 0.08, 0.04])
    return lane


def test_lane_sample_is_lane_step_fk_on_the_lane_buffers():
    """app.run.joint_servo_kernel.lane_sample (what ArmLane.step calls) gives, bit for bit, what
    lane_step_fk gives on the same state and inputs given as separate arrays."""
    lane = _dragged_lane()
    for k in range(150):  # into the drag: saturation, sliding joints
        lane.step(k * 1e-3)
    arm, kern = lane.plant, lane.kernel
    lay = lane_kernel.arm_layout(arm.nv, arm.dof, arm.buffers.KIN.shape[0], arm.buffers.EP.size)
    A, C = lane.A.copy(), kern.C.copy()

    def view(name):
        o, shape = lay[name]
        return A[o : o + int(np.prod(shape))].reshape(shape)

    X, JF, EP = view("X").copy(), view("JF").copy(), view("EP").copy()
    rng = np.random.default_rng(5)
    M = arm.mass_matrix() + np.diag(np.full(arm.nv, 0.5))
    nle = rng.normal(size=arm.nv)
    tgt = np.ascontiguousarray(arm.hand_target, dtype=float)
    out = np.empty((8, arm.dof))
    status = lane_kernel.lane_sample(C, A, M, nle, tgt, True, out)
    CP, CS = kern.CP.copy(), kern.CS.copy()
    out2, sat2 = np.empty((7, arm.dof)), np.empty(arm.dof, bool)
    Xn, OB, JFn, J = np.empty_like(X), np.empty((6, 3)), np.empty_like(JF), np.empty((3, arm.nv))
    EP[19] = 1.0
    status2 = lane_kernel.lane_step_fk(CP, CS, kern.fd.copy(), out2, sat2, view("PP"), X, Xn, M,
                                       nle, JF, view("KIN"), view("FP"), tgt, EP, OB, JFn, J)
    assert status == status2
    np.testing.assert_array_equal(out[:7], out2)
    np.testing.assert_array_equal(out[7] != 0.0, sat2)
    np.testing.assert_array_equal(view("X"), Xn)  # the new state, in place
    np.testing.assert_array_equal(view("OB"), OB)
    np.testing.assert_array_equal(view("JF"), JFn)
    np.testing.assert_array_equal(view("J"), J)
    np.testing.assert_array_equal(C[lane_kernel.N_CP : lane_kernel.N_CP + lane_kernel.N_CS], CS)


def test_lane_updates_its_buffers_in_place_and_the_arm_hands_out_copies():
    """While a lane runs, the arm's state array is the same object step after step (the
    lane's buffer); what the arm hands out are copies that keep their values, and samples
    keep theirs."""
    lane = _dragged_lane()
    lane.step(0.0)
    arm = lane.plant
    X = arm.buffers.X
    q, x, f, J = arm.q, arm.x, arm.f_sensor, arm.J
    keep = [a.copy() for a in (q, x, f, J)]
    samples = [lane.step(k * 1e-3) for k in range(1, 60)]
    assert arm.buffers.X is X and np.shares_memory(X, lane.A)
    for a, b in zip((q, x, f, J), keep):
        np.testing.assert_array_equal(a, b)
    assert not np.array_equal(arm.q, keep[0])
    taus = np.array([s.tau for s in samples])
    assert len({tuple(t) for t in taus}) > 50  # each sample kept its own τ
    np.testing.assert_array_equal(samples[-1].saturated, np.abs(taus[-1]) >= GAINS.F * (1 - 1e-12))


def test_lane_picks_up_arrays_replaced_behind_its_back():
    """arm.q = ..., arm.step() or arm.reset() replace the arm's arrays: the lane packs them at
    its next step and carries on exactly as a lane that saw the same values."""
    a, b = _dragged_lane(), _dragged_lane()
    for k in range(40):
        a.step(k * 1e-3), b.step(k * 1e-3)
    q = a.plant.q.copy()
    a.plant.q = q  # same values, new array
    for k in range(40, 80):
        np.testing.assert_array_equal(a.step(k * 1e-3).tau, b.step(k * 1e-3).tau)
    for lane in (a, b):
        lane.plant.step(np.zeros(6))  # the Plant protocol's own step, in between
    for k in range(80, 120):
        np.testing.assert_array_equal(a.step(k * 1e-3).tau, b.step(k * 1e-3).tau)
    a.plant.q = q + 0.01  # a real change is seen from the next sample on
    sa, sb = a.step(0.12), b.step(0.12)
    np.testing.assert_array_equal(sa.p, q + 0.01)  # p(k) is the q just set
    assert not np.array_equal(sa.p, sb.p)
