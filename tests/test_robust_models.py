"""The sensor delay (1-DOF) and the payload (arm) as uncertainty: the models behind the
``delay`` and ``payload`` names (plants/sensor.py, plants/arm.py) and what robust does
with them."""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin
import pytest

from app.experiments.common import run_1dof
from app.experiments.exp1 import lane_metrics
from app.io.presets import build_lanes, hand_motion, load_preset, parse_preset, preset_to_toml
from app.map import cells
from app.map.executors import LocalExecutor, SerialExecutor
from app.robust import uncertainty as unc
from app.robust.compute import compute_robust
from app.robust.tune import TuneSetup, evaluate, split_size
from app.run.arm_lanes import make_arm_lane, run_arm
from app.run.loop import Lane
from app.run.loop import run as loop_run
from controllers import Gains
from plants.arm import Arm, ArmParamError, ArmParams

G = 9.81


# -- payload: the model ---------------------------------------------------------------------
@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_payload_adds_m_JtJ_to_the_inertia(backend):
    """A point mass m at the tool point has kinetic energy ½ m |J v|², so it adds
    m Jᵀ J to M(q) (J the tool point's translational Jacobian)."""
    q0 = (0.3, -1.1, 1.4, -0.6, 0.9, 0.2)
    base = Arm(ArmParams(q0=q0), backend=backend)
    heavy = Arm(ArmParams(q0=q0, payload=2.5), backend=backend)
    J = base.jacobian()
    np.testing.assert_allclose(heavy.mass_matrix() - base.mass_matrix(), 2.5 * J.T @ J,
                               rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(heavy.jacobian(), J)  # the same kinematics


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_compensated_gravity_leaves_the_payload_weight_on_the_joints(backend):
    """With gravity "compensated" for the arm alone, the payload's weight m g pulls the
    tool down: its torque is Jᵀ (0, 0, m g), and from rest, with no friction and no
    servo torque, one step gives v = -h M⁻¹ Jᵀ (0, 0, m g)."""
    q0 = (0.3, -1.1, 1.4, -0.6, 0.9, 0.2)
    kw = dict(q0=q0, coulomb=0.0, viscous=0.0, ground=False, limit_stiffness=0.0,
              limit_damping=0.0)
    arm = Arm(ArmParams(payload=1.5, **kw), backend=backend)
    J = arm.jacobian()
    tau_g = J.T @ np.array([0.0, 0.0, 1.5 * G])
    np.testing.assert_allclose(arm.payload_gravity(arm.q), tau_g, rtol=1e-9, atol=1e-9)
    # the compensation (what the servo is given) is the arm's alone
    alone = Arm(ArmParams(**kw), backend=backend)
    np.testing.assert_allclose(arm.gravity_torque(), alone.gravity_torque(), atol=1e-9)
    M = arm.mass_matrix()
    arm.step(np.zeros(6))
    np.testing.assert_allclose(arm.v, -arm.dt * np.linalg.solve(M, tau_g), rtol=1e-9,
                               atol=1e-12)
    assert arm.tool_velocity()[2] < 0.0  # the tool sinks
    # without a payload, nothing moves
    alone.step(np.zeros(6))
    assert not alone.v.any()


def test_uncompensated_gravity_carries_the_whole_weight_and_zero_none():
    q0 = (0.3, -1.1, 1.4, -0.6, 0.9, 0.2)
    for gravity in ("uncompensated", "zero"):
        arm = Arm(ArmParams(q0=q0, payload=1.5, gravity=gravity))
        assert arm.payload_gravity(arm.q) is None  # in the dynamics model itself, or none
    a = Arm(ArmParams(q0=q0, payload=1.5, gravity="uncompensated"))
    b = Arm(ArmParams(q0=q0, gravity="uncompensated"))
    J = b.jacobian()
    np.testing.assert_allclose(a.gravity_torque() - b.gravity_torque(),
                               J.T @ np.array([0.0, 0.0, 1.5 * G]), rtol=1e-9, atol=1e-9)


def test_bad_payload_is_refused():
    with pytest.raises(ArmParamError, match="payload"):
        ArmParams(payload=-1.0)


def test_payload_does_not_leak_into_the_cached_model():
    heavy = Arm(ArmParams(payload=3.0))
    plain = Arm(ArmParams())
    j = plain.model.frames[plain.tool_frame_id].parentJoint
    assert heavy.model.inertias[j].mass == pytest.approx(plain.model.inertias[j].mass + 3.0)
    assert isinstance(plain.model.inertias[j], pin.Inertia)


# -- as uncertainty -------------------------------------------------------------------------
def test_apply_sets_delay_in_whole_samples_and_payload_in_kg():
    p = load_preset("exp1-pole")
    assert unc.apply(p, {"delay": 2.4}).sensor["delay"] == 2
    assert unc.apply(p, {"delay": 2.6}).sensor["delay"] == 3
    assert unc.nominal(p, "delay") == 0.0
    arm = load_preset("exp4")
    assert unc.apply(arm, {"payload": 1.25}).plant["payload"] == 1.25
    assert unc.nominal(arm, "payload") == 0.0
    assert unc.make_box(p, ["delay:0:4"]) == {"delay": (0.0, 4.0)}
    box = unc.make_box(p, ["delay:0:4", "mass:6:10"])
    for s in (unc.make_samples(p, box, 20, seed=1), unc.make_samples(p, box, 9, grid=True),
              unc.make_samples(p, box, 7, fresh=True)):
        d = s.values[:, 0]
        assert np.array_equal(d, np.round(d)) and d.min() >= 0 and d.max() <= 4
        assert len(set(s.values[:, 1].tolist())) > 2  # the other column is left alone


def test_robust_over_the_delay_equals_single_runs_and_the_delay_hurts():
    p = load_preset("exp1-pole")
    box = unc.make_box(p, ["delay:0:8"])
    s = unc.make_samples(p, box, 6, seed=2)
    res = compute_robust(p, box, s, ["psmc2+aff"], duration=2.0, executor="serial")
    for i in range(len(s)):
        d = int(np.floor(s.values[i, 0] + 0.5))
        q = parse_preset(preset_to_toml(dataclasses.replace(p, sensor=dict(p.sensor,
                                                                          delay=d))))
        (lane,) = build_lanes(q, ["psmc2+aff"])
        (tr,) = run_1dof([lane], 2.0, q.dt, hand_motion=hand_motion(q, lane.plant),
                         on_diverge="stop")
        m = lane_metrics(tr, cells.T_RMS_FROM)
        for k, x in m.items():
            assert np.array_equal(res.metrics["psmc2+aff"][k][i], x, equal_nan=True), (i, k)
    # the corner of 8 samples bounces off the pole where the nominal (no delay) does not
    m = res.metrics["psmc2+aff"]
    hi = int(np.argmax(s.values[:, 0]))
    assert s.values[hi, 0] == 8.0 and s.values[0, 0] == 0.0
    assert m["lost_contact"][0] == 0.0 and m["lost_contact"][hi] > 0.1
    assert res.labels["psmc2+aff"][hi] == "bouncing"
    assert m["rms_err"][hi] > 2 * m["rms_err"][0]


def test_robust_over_the_payload_on_exp4():
    p = load_preset("exp4")
    box = unc.make_box(p, ["payload:0:3"])
    s = unc.make_samples(p, box, 3)
    res = compute_robust(p, box, s, ["psmc2+aff"], duration=2.5, executor="serial")
    path = res.metrics["psmc2+aff"]["path_rms"]
    assert s.values[0, 0] == 0.0 and s.values[2, 0] == 3.0
    assert path[2] != path[0]  # the payload changed the run


# -- speed paths give the same results --------------------------------------------------------
def test_a_trial_cut_across_workers_equals_one_serial_chunk():
    """tune cuts each trial's samples in one chunk per worker (split_size): the labels and
    metrics are those of one serial chunk, to the bit."""
    p = load_preset("exp1-rubber")
    box = unc.make_box(p, ["mass:6:10", "coulomb:5:15"])
    setup = TuneSetup(p, box, unc.make_samples(p, box, 9, seed=3), ("K", "m"), (0.25, 4.0),
                      "psmc2+aff", 1.0, 2, 0, 5)
    ex = LocalExecutor(2)
    try:
        assert split_size(p, 9, ex) == 5 and split_size(p, 9, SerialExecutor()) is None
        got = evaluate(setup, {"K": 1.7, "m": 0.6}, ex)
    finally:
        ex.close()
    ref = evaluate(setup, {"K": 1.7, "m": 0.6}, SerialExecutor())
    assert got.labels == ref.labels
    for k, a in ref.metrics["psmc2+aff"].items():
        np.testing.assert_array_equal(got.metrics["psmc2+aff"][k], a)


def test_every_arm_path_carries_the_payload_alike():
    """The fused lane (numba), the numpy backend and a plain Lane through app.run.loop give
    the same traces with a payload, and they differ from the arm without one."""
    gains = Gains(K=np.full(6, 5000.0), B=np.full(6, 50.0), L=np.full(6, 1000.0), M=1.0,
                  H=0.2, J=0.01, F=np.array([40.0, 40.0, 20.0, 8.0, 8.0, 8.0]))
    params = ArmParams(payload=2.0)

    def lane(backend, p=params):
        return make_arm_lane("psmc2+aff", gains, (0.5, 0.5), arm_params=p, backend=backend)

    fused = run_arm([lane("numba")], 0.4)[0]
    numpy_ = run_arm([lane("numpy")], 0.4)[0]
    ref = lane("numba")
    plain = loop_run([Lane(ref.name, ref.servo, ref.admittance, ref.plant, ref.f_d)], 0.4,
                     1e-3)[0]
    bare = run_arm([lane("numba", ArmParams())], 0.4)[0]
    scale = np.abs(fused.p).max()
    for other in (numpy_, plain):
        assert np.abs(other.p - fused.p).max() <= 1e-8 * scale
        assert np.abs(other.tau - fused.tau).max() <= 1e-8 * np.abs(fused.tau).max()
    # the servo holds the arm against the payload's weight: torque on joints 2-3 (the
    # shoulder and elbow lift it), none needed without it
    assert np.abs(bare.tau[-1]).max() < 1e-6
    assert np.abs(fused.tau[-1, 1:3]).min() > 1.0
