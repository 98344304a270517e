"""The pinocchio arm: energy, exact friction, Jᵀ force mapping, robots, gravity modes, contact."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
import trimesh
from friction_util import box_qp_reference, random_box_qp
from run_util import kernel_and_plain_lanes, run_dragged

from app.run.arm_lanes import limit_virtual_object, make_arm_lane, run_arm
from controllers import Gains
from plants.arm import Arm, ArmParamError, ArmParams, solve_friction
from plants.hand import HandParams, SpringHand
from plants.sensor import ForceSensor, SensorParams
from plants.task_env import PlaneWall, Pole, TaskEnvError

ROBOTS = ("ur5", "panda", "ur10")


def energy_run(substeps: int, steps: int = 1000):
    arm = Arm(ArmParams(gravity="uncompensated", coulomb=0.0, viscous=0.0, substeps=substeps,
                        ground=False))  # it falls through a large swing: no floor to hit
    zero = np.zeros(arm.dof)
    e = [arm.energy()]
    ke = [0.0]
    for _ in range(steps):
        arm.step(zero)
        e.append(arm.energy())
        ke.append(0.5 * arm.v @ arm.mass_matrix() @ arm.v)
    return np.array(e), np.array(ke), arm


def test_energy_conserved_without_friction_and_control():
    """Gravity on, τ = 0, no friction: |E(t) − E(0)| ≤ 0.2 % of the peak kinetic energy over 1 s.

    The arm falls through a large swing (peak kinetic energy 73 J; measured drift 0.065 J with
    1 substep, 0.016 J with 4). Semi-implicit Euler is first order, so 4 substeps must shrink
    the drift at least twofold.
    """
    e, ke, arm = energy_run(1)
    assert ke.max() > 10.0  # it really moved
    drift = np.abs(e - e[0]).max()
    assert drift <= 2e-3 * ke.max(), (drift, ke.max())
    e4, _, _ = energy_run(4)
    assert np.abs(e4 - e4[0]).max() < 0.5 * drift


def test_friction_never_increases_energy_and_stops_exactly():
    """No gravity, τ = 0, initial velocity, Coulomb + viscous: E(k+1) ≤ E(k); all joints then
    stop exactly (v == 0, not just small)."""
    arm = Arm(ArmParams(gravity="zero"))
    arm.reset(v0=np.array([1.0, -0.8, -0.6, 2.0, -2.0, 3.0]))  # stays inside the limits
    zero = np.zeros(arm.dof)
    e = [arm.energy()]
    for _ in range(3000):
        arm.step(zero)
        e.append(arm.energy())
    e = np.array(e)
    assert np.all(np.diff(e) <= 1e-12 * e[0]), np.diff(e).max()
    assert e[0] > 1.0
    assert np.all(arm.v == 0.0)
    q = arm.q.copy()
    for _ in range(100):
        arm.step(zero)
    assert np.array_equal(arm.q, q)


def test_friction_with_gravity_dissipates():
    """Gravity uncompensated and friction on: the fall loses energy vs the frictionless fall."""
    e0, _, _ = energy_run(1, steps=500)
    arm = Arm(ArmParams(gravity="uncompensated"))
    e = [arm.energy()]
    for _ in range(500):
        arm.step(np.zeros(6))
        e.append(arm.energy())
    e = np.array(e)
    assert e[-1] < e0[-1] - 1.0
    # never above the frictionless integrator's own error bound
    assert np.all(np.diff(e) <= 1e-3 * np.abs(e0 - e0[0]).max() + 1e-9)


def test_joints_below_friction_bound_stay_exactly_at_rest():
    arm = Arm(ArmParams())
    q0 = arm.q.copy()
    tau = 0.9 * arm.coulomb * np.array([1, -1, 1, -1, 1, -1])
    for _ in range(1000):
        arm.step(tau)
    assert np.array_equal(arm.q, q0)
    assert np.all(arm.v == 0.0)
    np.testing.assert_allclose(arm.lam, 1e-3 * tau, rtol=1e-12)  # the friction holds τ exactly


def test_coupled_joint_stays_exactly_at_rest_while_another_slides():
    """Joint 1 and 3 are driven above their bound; joint 2 (bound 60 N·m) must hold exactly
    against the inertial coupling torque through M(q), which is nonzero."""
    arm = Arm(ArmParams(coulomb=(2.0, 60.0, 1.0, 1.0, 1.0, 1.0), gravity="zero"))
    q2 = arm.q[1]
    tau = np.array([12.0, 0.0, 6.0, 0.0, 0.0, 0.0])
    held = []
    for _ in range(500):
        arm.step(tau)
        held.append(arm.lam[1])
    assert arm.v[0] > 0.5 and abs(arm.v[2]) > 0.3
    assert arm.q[1] == q2 and arm.v[1] == 0.0
    assert 0.0 < np.abs(held).max() < 60e-3  # coupling impulse is real and within the bound


def test_joint_slides_above_friction_bound():
    arm = Arm(ArmParams(mode="base_joint", viscous=0.0))
    F_c = arm.coulomb[0]
    arm.step(np.array([1.1 * F_c]))
    assert arm.v[0] > 0
    A = arm.mass_matrix()[0, 0]
    np.testing.assert_allclose(arm.v[0], 1e-3 * 0.1 * F_c / A, rtol=1e-9)


@pytest.mark.parametrize("seed", range(20))
def test_solve_friction_satisfies_kkt(seed):
    """Random SPD W: the result meets the box-LCP conditions and equals a projected-gradient
    reference solution (scipy) of the dual QP min ½λᵀWλ − λᵀu, |λ| ≤ c."""
    rng = np.random.default_rng(seed)
    W, u, c = random_box_qp(rng)
    v, lam = solve_friction(W, u, c)
    np.testing.assert_allclose(v, u - W @ lam, atol=1e-12)
    assert np.all(np.abs(lam) <= c * (1 + 1e-12))
    moving = v != 0.0
    np.testing.assert_allclose(lam[moving], c[moving] * np.sign(v[moving]), rtol=1e-12)
    # reference: the dual box QP by scipy's bounded quasi-Newton solver
    np.testing.assert_allclose(lam, box_qp_reference(W, u, c), atol=1e-5)


def finite_difference_jacobian(arm: Arm, q: np.ndarray, eps: float = 1e-6) -> np.ndarray:
    m, d = arm.model, arm.model.createData()
    Jfd = np.zeros((3, arm.nv))
    for i in range(arm.nv):
        dq = np.zeros(arm.nv)
        dq[i] = eps
        pin.framesForwardKinematics(m, d, q + dq)
        xp = d.oMf[arm.tool_frame_id].translation.copy()
        pin.framesForwardKinematics(m, d, q - dq)
        xm = d.oMf[arm.tool_frame_id].translation.copy()
        Jfd[:, i] = (xp - xm) / (2 * eps)
    return Jfd


@pytest.mark.parametrize("robot", ROBOTS)
def test_jacobian_transpose_matches_virtual_work(robot):
    """measured_force = Jᵀ f with J from finite differences of the tool point: τ·δq = f·δx."""
    arm = Arm(ArmParams(robot=robot), hand=SpringHand(HandParams(stiffness=500.0, damping=0.0)))
    arm.hand_target = arm.tool_position() + np.array([0.03, -0.02, 0.05])
    arm.reset()
    f = arm.f_sensor
    assert np.linalg.norm(f) > 10.0
    Jfd = finite_difference_jacobian(arm, arm.q)
    np.testing.assert_allclose(arm.measured_force(), Jfd.T @ f, rtol=1e-6, atol=1e-7)
    dq = np.random.default_rng(0).normal(size=arm.nv) * 1e-7
    d = arm.model.createData()
    pin.framesForwardKinematics(arm.model, d, arm.q + dq)
    dx = d.oMf[arm.tool_frame_id].translation - arm.tool_position()
    np.testing.assert_allclose(arm.measured_force() @ dq, f @ dx, rtol=1e-5)


def test_hand_force_accelerates_the_arm_as_minus_f_through_jacobian():
    """The sensor reads f = −h (robot -> hand); the arm feels +h: v(1) = h·A⁻¹ Jᵀ h exactly."""
    k = 400.0
    arm = Arm(ArmParams(gravity="zero", coulomb=0.0, viscous=0.0),
              hand=SpringHand(HandParams(stiffness=k, damping=0.0, max_force=1e3)))
    offset = np.array([0.0, 0.05, 0.0])
    arm.hand_target = arm.tool_position() + offset
    arm.reset()
    np.testing.assert_allclose(arm.f_sensor, -k * offset, rtol=1e-12)
    J = arm.jacobian()
    A = arm.mass_matrix()
    arm.step(np.zeros(6))
    np.testing.assert_allclose(arm.v, 1e-3 * np.linalg.solve(A, J.T @ (k * offset)), rtol=1e-9)
    assert arm.xdot @ offset > 0  # moves toward the hand


def test_hand_force_is_capped():
    arm = Arm(hand=SpringHand(HandParams(stiffness=1000.0, damping=0.0, max_force=20.0)))
    arm.hand_target = arm.tool_position() + np.array([0.0, 0.0, 0.5])
    arm.reset()
    np.testing.assert_allclose(np.linalg.norm(arm.f_sensor), 20.0, rtol=1e-12)


@pytest.mark.parametrize("robot", ROBOTS)
def test_robot_loads_steps_one_second_and_meshes_load(robot):
    arm = Arm(ArmParams(robot=robot))
    assert arm.dof == arm.model.nv == (7 if robot == "panda" else 6)
    assert len(arm.joint_names) == arm.dof
    q0 = arm.q.copy()
    for _ in range(1000):  # compensated gravity, τ = 0: exactly still
        arm.step(np.zeros(arm.dof))
    assert np.array_equal(arm.q, q0)
    arm.hand_target = arm.tool_position() + np.array([0.0, 0.1, 0.0])
    for _ in range(1000):
        arm.step(np.zeros(arm.dof))
    assert arm.is_finite()
    assert arm.tool_position()[1] - (arm.hand_target[1] - 0.1) > 0.01  # dragged by the hand
    geoms = arm.visual_model.geometryObjects
    assert len(geoms) >= arm.dof
    for g in geoms:
        mesh = trimesh.load(g.meshPath, force="mesh")
        assert len(mesh.vertices) > 10 and len(mesh.faces) > 10
    assert arm.visual_model.ngeoms == len(geoms)


def test_panda_fingers_locked():
    arm = Arm(ArmParams(robot="panda"))
    assert not any("finger" in n for n in arm.joint_names)
    assert arm.tool_frame == "panda_hand_tcp"


def test_gravity_modes():
    comp = Arm(ArmParams(gravity="compensated", coulomb=0.0))
    unc = Arm(ArmParams(gravity="uncompensated", coulomb=0.0))
    for _ in range(200):
        comp.step(np.zeros(6))
        unc.step(np.zeros(6))
    assert np.array_equal(comp.q, comp.q0)
    assert np.abs(unc.q - unc.q0).max() > 0.05
    g = comp.gravity_torque()
    assert np.abs(g[1]) > 20.0  # the shoulder holds tens of N·m
    np.testing.assert_allclose(comp.motor_torque(np.ones(6)), 1.0 + g)
    zero = Arm(ArmParams(gravity="zero"))
    np.testing.assert_allclose(zero.motor_torque(np.ones(6)), np.ones(6))


def test_base_joint_mode_holds_other_joints_exactly():
    arm = Arm(ArmParams(mode="base_joint", gravity="uncompensated"))
    assert arm.dof == 1
    q0 = arm.q.copy()
    for _ in range(500):
        arm.step(np.array([10.0]))
    assert arm.q[0] > q0[0] + 0.05
    assert np.array_equal(arm.q[1:], q0[1:]) and np.all(arm.v[1:] == 0.0)
    assert arm.position().shape == (1,) and arm.measured_force().shape == (1,)


def test_soft_joint_limit_pushes_back():
    arm = Arm(ArmParams(robot="ur5", gravity="zero", coulomb=0.0))
    q = arm.q0.copy()
    q[2] = arm.upper[2] + 0.01
    arm.reset(q0=q)
    arm.step(np.zeros(6))
    assert arm.v[2] < 0


def test_wall_contact_enters_dynamics_and_sensor():
    hand = SpringHand(HandParams(stiffness=2000.0, damping=50.0))
    arm = Arm(ArmParams(gravity="zero"), hand=hand)
    x0 = arm.tool_position()
    wall = PlaneWall(point=tuple(x0 - [0.0, 0.0, 0.02]), normal=(0.0, 0.0, 1.0), stiffness=5e3)
    arm.environment = wall
    arm.hand_target = x0 - np.array([0.0, 0.0, 0.2])  # pull down into the wall
    arm.reset()
    for _ in range(3000):
        arm.step(np.zeros(6))
    f_env, f_hand = arm.f_env, arm.f_hand
    assert f_env[2] < -10.0  # robot pushes down on the wall (docs/errata.md's sign)
    assert wall.depth(arm.tool_position()) > 0
    np.testing.assert_allclose(arm.f_sensor, f_env + f_hand)
    assert abs(np.linalg.norm(arm.xdot)) < 1e-2  # settled against the wall


def test_environment_laws():
    wall = PlaneWall(point=(0, 0, 0), normal=(0, 0, 2.0), stiffness=1e4, damping=0.0)
    np.testing.assert_allclose(wall.force(np.array([0, 0, -0.01]), np.zeros(3)), [0, 0, -100.0])
    assert np.all(wall.force(np.array([0, 0, 0.01]), np.zeros(3)) == 0)
    # unilateral: fast retreat does not pull
    sticky = PlaneWall(point=(0, 0, 0), normal=(0, 0, 1), stiffness=1e4, damping=1e4)
    assert np.all(sticky.force(np.array([0, 0, -0.001]), np.array([0, 0, 10.0])) == 0)
    rubber = PlaneWall(point=(0, 0, 0), normal=(0, 0, 1), law="rubber", damping=0.0)
    x = 0.01
    np.testing.assert_allclose(-rubber.force(np.array([0, 0, -x]), np.zeros(3))[2],
                               7.02e7 * x**3.28 + 600 * x)
    pole = Pole(center=(0.0, 0.0), radius=0.02, tool_radius=0.01, stiffness=1e4, damping=0.0)
    f = pole.force(np.array([0.025, 0.0, 0.5]), np.zeros(3))
    np.testing.assert_allclose(f, [-50.0, 0.0, 0.0])
    assert np.all(pole.force(np.array([0.025, 0.0, 3.0]), np.zeros(3)) == 0)  # above the pole
    with pytest.raises(TaskEnvError, match="law"):
        PlaneWall(law="glue")
    with pytest.raises(TaskEnvError, match="radius"):
        Pole(radius=0.0)


def test_bad_parameters_name_the_field():
    with pytest.raises(ArmParamError, match="gravity"):
        ArmParams(gravity="moon")
    with pytest.raises(ArmParamError, match="mode"):
        ArmParams(mode="cartesian")
    with pytest.raises(ArmParamError, match="coulomb"):
        ArmParams(coulomb=-1.0)
    with pytest.raises(ArmParamError, match="coulomb"):
        Arm(ArmParams(coulomb=(1.0, 2.0)))
    with pytest.raises(ArmParamError, match="robot"):
        Arm(ArmParams(robot="no_such_robot"))
    with pytest.raises(ArmParamError, match="substeps"):
        ArmParams(substeps=0)


def test_sensor_noise_is_seeded_and_filtered():
    def reading(seed, cutoff):
        arm = Arm(hand=SpringHand(HandParams(stiffness=500.0)),
                  sensor=ForceSensor(SensorParams(noise_std=1.0, cutoff_hz=cutoff, seed=seed)))
        arm.hand_target = arm.tool_position() + np.array([0.0, 0.02, 0.0])
        out = []
        for _ in range(300):
            arm.step(np.zeros(6))
            out.append(arm.f_sensor - arm.f_true)
        return np.array(out)

    a, b = reading(1, None), reading(1, None)
    np.testing.assert_array_equal(a, b)
    assert 0.8 < a.std() < 1.2
    assert reading(1, 20.0)[100:].std() < 0.5 * a.std()


@pytest.mark.parametrize("variant", ["psmc2+aff", "psmc", "spid+aff"])
def test_fused_kernel_equals_the_lead_servo_and_admittance(variant):
    """run_arm with ArmLane's JointControl gives the traces of app.run.loop.run on a plain
    Lane (controllers' servo.step and Admittance.step), through saturation, to rounding."""
    gains = Gains(K=np.full(6, 5000.0), B=np.full(6, 50.0), L=np.full(6, 1000.0), M=1.0,
                  H=0.2, J=0.01, F=np.array([5.0, 5.0, 3.0, 2.0, 2.0, 2.0]))

    fused, plain = kernel_and_plain_lanes(variant, gains)
    a, b = run_dragged(fused, plain, 0.4)  # the tool dragged at (0, 0.1, 0.05) m/s
    for name in ("p", "p_d", "tau", "f", "sigma"):  # rounding: 1e-8 of the signal's range
        x, y = getattr(a, name), getattr(b, name)
        np.testing.assert_allclose(x, y, rtol=0, atol=1e-8 * np.abs(y).max(), err_msg=name)
    assert a.saturated.any() and (~a.saturated).any()
    # the servo object sees the kernel's state (views), so it can carry on by itself
    fused.servo.step(fused.kernel.p_d, fused.plant.position())


def test_kernel_picks_up_live_gain_and_virtual_object_changes():
    gains = Gains(K=np.full(6, 5000.0), B=np.full(6, 50.0), L=np.full(6, 1000.0), M=1.0,
                  H=0.2, J=0.01, F=np.full(6, 5.0))
    fused, plain = kernel_and_plain_lanes("psmc2+aff", gains)
    for lane in (fused, plain):
        lane.reset()
        lane.plant.hand_target = lane.plant.tool_position() + np.array([0.0, 0.05, 0.0])
    limit_virtual_object(plain.admittance, plain.plant)  # what ArmLane.reset does
    for k in range(300):
        if k == 100:
            for lane in (fused, plain):
                lane.servo.gains = gains.replace(F=np.full(6, 1.0), K=np.full(6, 8000.0))
                lane.admittance.set_params(np.full(6, 0.2), 2.0)
        sa, sb = fused.step(k * 1e-3), plain.step(k * 1e-3)
        np.testing.assert_allclose(sa.tau, sb.tau, rtol=0, atol=1e-8 * 5.0)
    assert np.abs(sa.tau).max() <= 1.0




def test_base_joint_lane_with_noisy_sensor_runs_and_holds_the_other_joints():
    gains = Gains(K=2000.0, B=40.0, L=500.0, M=2.0, H=0.2, J=0.01, F=4.0)
    lane = make_arm_lane("psmc2+aff", gains, (1.0, 1.0), arm_params=ArmParams(mode="base_joint"),
                         sensor=SensorParams(noise_std=0.5, cutoff_hz=30.0, seed=3))

    class Push:
        def __init__(self, x0):
            self.x0 = x0

        def target(self, t):
            return self.x0 + np.array([0.0, 0.05, 0.0])

    q0 = lane.plant.q.copy()
    tr = run_arm([lane], 1.0, hand_motion=Push(lane.plant.tool_position()))[0]
    assert tr.p.shape == (1000, 1) and tr.tau.shape == (1000, 1)
    assert np.all(np.abs(tr.tau) <= 4.0)
    assert abs(tr.p[-1, 0] - q0[0]) > 0.01  # the hand turned the base joint
    assert np.array_equal(lane.plant.q[1:], q0[1:])
    assert np.std(np.diff(tr.f[:, 0])) > 0  # noise reached the admittance
