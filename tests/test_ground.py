"""The floor the arm stands on (ArmParams.ground, on by default; plants.task_env.ground_plane).

The tool point meets it like any environment (in f_env, so the force sensor sees it); the
origins of the elbow and wrist joints meet it through the same penalty law, their push
entering the dynamics as J_cᵀ f_c and the joint-space reading that the admittance uses."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from app.io.presets import parse_preset, preset_to_toml
from app.sim import Simulation
from plants import arm_physics
from plants.arm import Arm, ArmParams
from plants.task_env import ground_plane

FALL = dict(gravity="uncompensated", coulomb=0.0, viscous=0.5)


def lowest_points(arm: Arm) -> tuple[float, float]:
    """Height of the tool point and the lowest ground joint's origin [m]."""
    d = arm.model.createData()
    pin.forwardKinematics(arm.model, d, arm.q)
    return float(arm.x[2]), min(float(d.oMi[j].translation[2]) for j in arm.ground_joints)


def fall(backend: str, ground: bool = True, steps: int = 1500):
    """τ = 0 with gravity acting: the arm collapses onto the floor (or through it). (It then
    flops about: the floor is frictionless and meets only points, so it does not settle.)"""
    arm = Arm(ArmParams(ground=ground, **FALL), backend=backend)
    lows, jf = [], []
    for _ in range(steps):
        arm.step(np.zeros(arm.dof))
        lows.append(lowest_points(arm))
        jf.append(arm.buffers.JF.copy())
    return arm, np.array(lows), np.array(jf)


def test_the_ground_joints_are_the_elbow_and_the_wrists():
    arm = Arm()
    assert [arm.model.names[j] for j in arm.ground_joints] == [
        "elbow_joint", "wrist_1_joint", "wrist_2_joint", "wrist_3_joint"]
    assert arm.ground is not None and ArmParams().ground is True


@pytest.mark.skipif(not arm_physics.AVAILABLE, reason="numba is not installed")
def test_collapsing_arm_lands_on_the_floor_the_same_in_both_backends():
    a, lows_a, jf_a = fall("numba")
    b, lows_b, jf_b = fall("numpy")
    np.testing.assert_allclose(a.q, b.q, rtol=0, atol=1e-9)
    np.testing.assert_allclose(jf_a, jf_b, rtol=0, atol=1e-7 * np.abs(jf_b).max())
    margin = a.params.ground_margin
    assert lows_a[:, 0].min() > -0.04  # the tool point: a few cm of give when it slams down
    assert lows_a[:, 1].min() > margin - 0.03  # the links' surface stays at the floor
    assert lows_a[:, 1].min() < margin + 0.01  # ... and the arm really lies on it


def test_without_the_ground_it_falls_through():
    _, lows, _ = fall("numpy", ground=False, steps=1000)
    assert min(lows[:, 0].min(), lows[:, 1].min()) < -0.2


def test_body_contact_torque_is_the_transpose_jacobian_of_the_push():
    """At a pose with the elbow's origin below the floor, the joint torque the ground adds
    is J_eᵀ (0, 0, −N) with N = k δ from the plane wall law (an independent computation)."""
    arm = Arm(ArmParams(q0=(0.0, 0.9, -0.2, 0.0, 0.0, 0.0), gravity="zero"), backend="numpy")
    m, d = arm.model, arm.model.createData()
    pin.forwardKinematics(m, d, arm.q)
    pin.computeJointJacobians(m, d, arm.q)
    pr = arm.params
    expect = np.zeros(arm.nv)
    pressed = 0
    for j in arm.ground_joints:
        depth = pr.ground_height + pr.ground_margin - d.oMi[j].translation[2]
        if depth > 0:
            pressed += 1
            Jj = pin.getJointJacobian(m, d, j, pin.LOCAL_WORLD_ALIGNED)[:3]
            expect += Jj.T @ np.array([0.0, 0.0, -pr.ground_stiffness * depth])
    assert pressed >= 1
    np.testing.assert_allclose(arm._ground_body_torque(), expect, rtol=1e-12)
    if arm_physics.AVAILABLE:
        nb = Arm(ArmParams(q0=(0.0, 0.9, -0.2, 0.0, 0.0, 0.0), gravity="zero"), backend="numba")
        np.testing.assert_allclose(nb.buffers.JF[0] - nb.J.T @ nb.f_true, expect, rtol=1e-9,
                                   atol=1e-9 * np.abs(expect).max())
        np.testing.assert_allclose(nb.measured_force(), nb.buffers.JF[0], rtol=1e-12)  # sensed


def test_tool_point_contact_is_an_environment_force_the_sensor_sees():
    arm = Arm(ArmParams(gravity="zero"))
    x0 = arm.tool_position()
    arm.hand_target = x0 - np.array([0.0, 0.0, x0[2] + 0.2])  # 20 cm below the floor
    for _ in range(3000):
        arm.step(np.zeros(arm.dof))
    f_floor = ground_plane().force(arm.x, arm.xdot)
    np.testing.assert_allclose(arm.f_env, f_floor)
    assert arm.f_env[2] < -50.0  # robot -> floor: pushing down
    assert arm.f_sensor[2] == pytest.approx(arm.f_true[2])
    assert arm.x[2] > -0.02


def test_switching_the_ground_live():
    arm = Arm(ArmParams(gravity="zero"))
    arm.set_ground(False)
    assert arm.ground is None and arm.ground_contacts() == []
    arm.hand_target = arm.tool_position() - np.array([0.0, 0.0, 0.6])
    for _ in range(1500):
        arm.step(np.zeros(arm.dof))
    assert arm.x[2] < -0.05  # nothing stops it
    arm.set_ground(True)
    arm.step(np.zeros(arm.dof))
    names = [c[0] for c in arm.ground_contacts()]
    assert "tool0" in names and np.linalg.norm(arm.f_env) > 0.0


def test_simulation_switch_and_export():
    sim = Simulation()
    assert sim.ground and all(sl.plant.ground is not None for sl in sim.lanes)
    sim.set_ground(False)
    assert not sim.ground and all(sl.plant.ground is None for sl in sim.lanes)
    text = preset_to_toml(sim.to_preset())
    assert parse_preset(text).plant["ground"] is False
    sim.set_compare(True)  # rebuilt lanes keep the switch
    assert all(sl.plant.ground is None for sl in sim.lanes)
    sim.set_ground(True)
    assert all(sl.plant.ground is not None for sl in sim.lanes)
