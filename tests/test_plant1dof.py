"""The 1-DOF plant, contacts, sensor and hands against closed forms and sign conventions."""

from __future__ import annotations

import math

import numpy as np
import pytest

from plants.contact import ContactError, NoContact, RubberSheet, Wall
from plants.hand import (
    BackAndForth,
    Circle,
    HandError,
    HandParams,
    SpringHand,
    SpringHand1D,
    fade,
)
from plants.joint1dof import Joint1DOF, Joint1DOFParams, PlantError
from plants.sensor import ForceSensor, SensorError, SensorParams

DT = 1e-3


def steps(plant, tau, n):
    """Apply ``tau`` (constant or callable of k) for n samples; return p, v arrays."""
    p, v = np.empty(n), np.empty(n)
    for k in range(n):
        plant.step_scalar(tau(k) if callable(tau) else tau)
        p[k], v[k] = plant.position_scalar(), plant.velocity_scalar()
    return p, v


# -- friction -------------------------------------------------------------------------------
@pytest.mark.parametrize("tau", [9.99, -9.99, 0.0, 5.0])
def test_friction_holds_exactly_still_below_the_bound(tau):
    plant = Joint1DOF(Joint1DOFParams(coulomb=10.0, viscous=5.0))
    plant.reset(0.123)
    p, v = steps(plant, tau, 2000)
    assert np.all(p == 0.123)
    assert np.all(v == 0.0)
    assert plant.stuck


def test_friction_holds_still_under_a_varying_force_below_the_bound():
    plant = Joint1DOF(Joint1DOFParams(coulomb=10.0))
    plant.reset(-0.05)
    p, v = steps(plant, lambda k: 9.9 * math.sin(2 * math.pi * 3.0 * k * DT), 3000)
    assert np.all(p == -0.05) and np.all(v == 0.0)


@pytest.mark.parametrize("tau", [15.0, -25.0])
def test_sliding_matches_the_analytic_acceleration(tau):
    M, Fc = 10.0, 10.0
    plant = Joint1DOF(Joint1DOFParams(mass=M, coulomb=Fc, viscous=0.0))
    plant.reset(0.0)
    n = 1000
    p, v = steps(plant, tau, n)
    a = (abs(tau) - Fc) / M * math.copysign(1.0, tau)
    t = (np.arange(n) + 1) * DT
    np.testing.assert_allclose(v, a * t, rtol=1e-12, atol=1e-15)
    # Semi-implicit Euler: p_k = a h² k(k+1)/2 = a t²/2 + a h t/2 (first-order error).
    np.testing.assert_allclose(p, a * t**2 / 2 + a * DT * t / 2, rtol=1e-9, atol=1e-15)
    assert abs(p[-1] - a * 1.0**2 / 2) < abs(a) * DT


def test_sliding_with_viscous_friction_tends_to_the_analytic_trajectory():
    M, Fc, c, tau = 10.0, 10.0, 5.0, 20.0
    plant = Joint1DOF(Joint1DOFParams(mass=M, coulomb=Fc, viscous=c))
    plant.reset(0.0)
    _, v = steps(plant, tau, 4000)
    t = (np.arange(4000) + 1) * DT
    v_exact = (tau - Fc) / c * (1 - np.exp(-c * t / M))
    assert np.max(np.abs(v - v_exact)) < 2e-3 * (tau - Fc) / c  # O(h) backward-Euler error


def test_a_sliding_mass_stops_where_friction_says_and_stays_stopped():
    M, Fc, v0 = 10.0, 10.0, 0.5
    plant = Joint1DOF(Joint1DOFParams(mass=M, coulomb=Fc, viscous=0.0))
    plant.reset(0.0, v0)
    p, v = steps(plant, 0.0, 1500)
    k_stop = int(np.flatnonzero(v == 0.0)[0])
    assert abs((k_stop + 1) * DT - M * v0 / Fc) <= 1.5 * DT  # stops after M v0 / Fc = 0.5 s
    assert np.all(v[k_stop:] == 0.0)  # no chattering around v = 0
    assert np.all(np.diff(v[:k_stop]) < 0)
    assert abs(p[-1] - v0**2 / (2 * Fc / M)) < v0 * DT


def test_friction_sticks_exactly_against_the_rubber():
    plant = Joint1DOF(environment=RubberSheet())
    plant.reset(-0.137)
    _, v = steps(plant, -16.0, 3000)  # pushes into the sheet; settles where |τ - f_env| <= F_c
    assert np.all(v[-1000:] == 0.0)
    st = plant.state()
    assert abs(-16.0 - st.f_env) <= 10.0 + 1e-9
    assert st.f_env < -5.0


# -- frictionless dynamics ------------------------------------------------------------------
def test_frictionless_mass_under_constant_force_follows_the_parabola():
    M, tau, v0 = 4.0, 3.0, -0.2
    plant = Joint1DOF(Joint1DOFParams(mass=M, coulomb=0.0, viscous=0.0))
    plant.reset(0.5, v0)
    n = 2000
    p, v = steps(plant, tau, n)
    t = (np.arange(n) + 1) * DT
    np.testing.assert_allclose(v, v0 + tau / M * t, rtol=0, atol=1e-12)
    exact = 0.5 + v0 * t + tau / (2 * M) * t**2
    assert np.max(np.abs(p - exact)) <= tau / M * DT * t[-1] / 2 + 1e-12


def test_frictionless_mass_on_a_spring_hand_oscillates_at_the_analytic_frequency():
    M, K = 10.0, 1000.0
    hand = SpringHand1D(HandParams(stiffness=K, damping=0.0, max_force=1e9))
    plant = Joint1DOF(Joint1DOFParams(mass=M, coulomb=0.0, viscous=0.0), hand=hand)
    plant.reset(0.05)
    plant.hand_target = 0.0
    n = 3000
    p, _ = steps(plant, 0.0, n)
    t = (np.arange(n) + 1) * DT
    exact = 0.05 * np.cos(math.sqrt(K / M) * t)
    assert np.max(np.abs(p - exact)) < 0.01 * 0.05


def test_elastic_joint_conserves_momentum_of_the_internal_spring():
    pr = Joint1DOFParams(elastic=True, coulomb=0.0, viscous=0.0)
    plant = Joint1DOF(pr)
    plant.reset(0.0)
    tau, n = 7.0, 800
    for _ in range(n):
        plant.step_scalar(tau)
    momentum = pr.motor_mass * plant.velocity_scalar() + pr.link_mass * plant.link_velocity
    assert momentum == pytest.approx(tau * n * DT, rel=1e-9)
    assert plant.position_scalar() != plant.link_position  # the spring did deflect


def test_elastic_joint_friction_on_the_motor_holds_it_still():
    plant = Joint1DOF(Joint1DOFParams(elastic=True), environment=Wall())
    plant.reset(0.0)
    _, v = steps(plant, 5.0, 1000)
    assert np.all(v == 0.0)


# -- contacts and signs ---------------------------------------------------------------------
def test_wall_force_sign_and_unilaterality():
    w = Wall(stiffness=1e5, damping=100.0, surface=0.02)
    assert w.force(0.03, 0.0) == 0.0
    assert w.force(0.01, 0.0) == pytest.approx(-1e5 * 0.01)
    assert w.force(0.01, -0.1) == pytest.approx(-(1e3 + 10.0))  # pressing: damping adds
    assert w.force(0.019, 5.0) == 0.0  # separating fast: never pulls
    ps = np.linspace(-0.05, 0.05, 101)
    vs = np.linspace(-1, 1, 101)
    fa = w.force_array(ps, vs)
    assert np.all(fa <= 0.0)
    np.testing.assert_allclose(fa, [w.force(p, v) for p, v in zip(ps, vs)], rtol=1e-14)


def test_rubber_is_the_papers_phi():
    r = RubberSheet(damping=0.0)
    for x in (0.001, 0.005, 0.01):
        phi = 7.02e7 * x**3.28 + 600 * x
        assert r.force(-0.137 - x, 0.0) == pytest.approx(-phi, rel=1e-12)
    assert r.force(-0.136, 0.0) == 0.0
    assert r.stiffness_bound(1e-6) == pytest.approx(600.0, rel=1e-2)  # 600 N/m at shallow depth
    shifted = RubberSheet(surface=-0.1, damping=0.0)
    assert shifted.force(-0.11, 0.0) == pytest.approx(r.force(-0.147, 0.0), rel=1e-12)
    assert r.phi(r.indentation_for(8.0)) == pytest.approx(8.0, rel=1e-9)
    assert 0.006 < r.indentation_for(8.0) < 0.0065  # 6.3 mm at 8 N
    assert np.all(RubberSheet().force_array(np.linspace(-0.2, 0, 50), np.linspace(-1, 1, 50)) <= 0)


def test_plant_reports_contact_with_the_papers_sign():
    plant = Joint1DOF(environment=Wall(surface=0.0))
    plant.reset(-0.0001)
    assert plant.measured_force()[0] == pytest.approx(-20.0)  # 2e5 N/m x 0.1 mm
    assert plant.position().shape == (1,) and plant.measured_force().shape == (1,)
    assert NoContact().force(-5.0, 1.0) == 0.0


def test_hand_force_sign_pulls_toward_the_target_and_sensor_reads_minus_h():
    hand = SpringHand1D(HandParams(stiffness=1000.0, damping=30.0, max_force=50.0))
    assert hand.force_on_robot(0.01, 0.0, 0.0) == pytest.approx(10.0)
    assert hand.sensor_force(0.01, 0.0, 0.0) == pytest.approx(-10.0)
    assert hand.force_on_robot(1.0, 0.0, 0.0) == 50.0  # capped
    assert hand.force_on_robot(0.0, 0.0, 1.0) == pytest.approx(-30.0)
    plant = Joint1DOF(Joint1DOFParams(coulomb=0.0), hand=hand)
    plant.reset(0.0)
    plant.hand_target = 0.02
    plant.step_scalar(0.0)
    assert plant.velocity_scalar() > 0.0  # pulled toward the target
    assert plant.measured_force_scalar() < 0.0  # f = -h: the robot "pushes" the hand back
    h3 = SpringHand(HandParams(stiffness=100.0, damping=0.0, max_force=5.0))
    f = h3.force_on_robot([1.0, 1.0, 0.0], np.zeros(3), np.zeros(3))
    assert np.linalg.norm(f) == pytest.approx(5.0) and f[0] == pytest.approx(f[1])


def test_scripted_motions():
    m = BackAndForth(amplitude=0.1, frequency=1.0, fade_in=2.0, center=0.3)
    assert m.target(0.0) == 0.3
    assert m.target(2.25) == pytest.approx(0.4)
    assert m.target(3.75) == pytest.approx(0.2)
    assert abs(m.target(0.25) - 0.3) < 0.1 * fade(0.25, 2.0) + 1e-12
    c = Circle(center=(0.1, 0.2, 0.3), radius=0.05, period=2.0, normal=(0, 0, 2), fade_in=1.0)
    np.testing.assert_allclose(c.target(0.0), [0.1, 0.2, 0.3])
    pts = np.array([c.target(t) for t in np.linspace(1.0, 3.0, 50)])
    np.testing.assert_allclose(np.linalg.norm(pts - [0.1, 0.2, 0.3], axis=1), 0.05, rtol=1e-12)
    np.testing.assert_allclose(pts[:, 2], 0.3, atol=1e-15)  # in the plane normal to z


# -- sensor ---------------------------------------------------------------------------------
def test_sensor_noise_is_seeded_and_has_the_given_std():
    def readings(seed):
        s = ForceSensor(SensorParams(noise_std=0.5, seed=seed), DT)
        s.reset(-3.0)
        return np.array([s.measure_scalar(-3.0) for _ in range(20000)])

    a, b, c = readings(7), readings(7), readings(8)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    assert np.mean(a) == pytest.approx(-3.0, abs=0.02)
    assert np.std(a) == pytest.approx(0.5, rel=0.03)
    s = ForceSensor(SensorParams(noise_std=0.5, seed=7), DT)
    s.reset(-3.0)
    again = np.array([s.measure_scalar(-3.0) for _ in range(20000)])
    np.testing.assert_array_equal(again, a)  # reset restarts the stream


@pytest.mark.parametrize("order", [1, 2])
def test_sensor_filter_has_unit_dc_gain(order):
    s = ForceSensor(SensorParams(cutoff_hz=20.0, order=order), DT)
    assert s.dc_gain() == pytest.approx(1.0, abs=1e-12)
    s.reset(0.0)
    y = [s.measure_scalar(-5.0) for _ in range(1000)]
    assert y[-1] == pytest.approx(-5.0, abs=1e-9)
    assert abs(y[0]) < 5.0 * 0.2  # it is a low-pass: the first reading lags
    v = ForceSensor(SensorParams(cutoff_hz=20.0, order=order), DT)
    v.reset(np.zeros(3))
    for _ in range(1000):
        out = v.measure(np.array([1.0, -2.0, 3.0]))
    np.testing.assert_allclose(out, [1.0, -2.0, 3.0], atol=1e-9)


def test_first_order_filter_time_constant():
    fc = 10.0
    s = ForceSensor(SensorParams(cutoff_hz=fc, order=1), DT)
    s.reset(0.0)
    n = round(1 / (2 * math.pi * fc) / DT)
    y = [s.measure_scalar(1.0) for _ in range(n)]
    assert y[-1] == pytest.approx(1 - math.exp(-n * DT * 2 * math.pi * fc), rel=1e-9)
    assert y[-1] == pytest.approx(1 - 1 / math.e, abs=0.01)


def test_second_order_filter_attenuates_above_cutoff():
    s = ForceSensor(SensorParams(cutoff_hz=10.0, order=2), DT)
    s.reset(0.0)
    t = np.arange(4000) * DT
    y = np.array([s.measure_scalar(math.sin(2 * math.pi * 100.0 * tk)) for tk in t])
    assert np.max(np.abs(y[2000:])) < 0.012  # Butterworth: -40 dB at 10x the cutoff


def test_sensor_vector_noise_is_seeded():
    def run(seed):
        s = ForceSensor(SensorParams(noise_std=0.1, seed=seed), DT)
        s.reset(np.zeros(3))
        return np.array([s.measure(np.ones(3)) for _ in range(100)])

    np.testing.assert_array_equal(run(1), run(1))
    assert run(1).shape == (100, 3)


# -- validation -----------------------------------------------------------------------------
@pytest.mark.parametrize(
    "make, field",
    [
        (lambda: Joint1DOFParams(mass=-1.0), "mass"),
        (lambda: Joint1DOFParams(coulomb=float("nan")), "coulomb"),
        (lambda: Joint1DOFParams(elastic=True, motor_mass=10.0), "motor_mass"),
        (lambda: Joint1DOFParams(substeps=-1), "substeps"),
        (lambda: Wall(stiffness=0.0), "stiffness"),
        (lambda: RubberSheet(damping=-1.0), "damping"),
        (lambda: SensorParams(noise_std=-0.1), "noise_std"),
        (lambda: SensorParams(order=3), "order"),
        (lambda: ForceSensor(SensorParams(cutoff_hz=600.0), DT), "cutoff_hz"),
        (lambda: HandParams(max_force=0.0), "max_force"),
        (lambda: BackAndForth(frequency=0.0), "frequency"),
    ],
)
def test_bad_parameters_name_the_field(make, field):
    with pytest.raises(ValueError, match=field):
        make()
    assert issubclass(PlantError, ValueError) and issubclass(ContactError, ValueError)
    assert issubclass(SensorError, ValueError) and issubclass(HandError, ValueError)


def test_runaway_is_not_finite():
    plant = Joint1DOF(Joint1DOFParams(coulomb=0.0, speed_limit=1.0))
    plant.reset(0.0)
    assert plant.is_finite()
    for _ in range(1000):
        plant.step_scalar(20.0)  # 2 m/s² for 1 s -> 2 m/s > 1 m/s
    assert not plant.is_finite()


def test_array_and_scalar_steps_agree_and_substeps_converge():
    a = Joint1DOF(environment=Wall(), dt=DT)
    b = Joint1DOF(environment=Wall(), dt=DT)
    fine = Joint1DOF(Joint1DOFParams(substeps=20), environment=Wall(), dt=DT)
    for plant in (a, b, fine):
        plant.reset(0.002)
    for k in range(400):
        tau = -15.0 * math.sin(k * DT * 7.0)
        a.step(np.array([tau]))
        b.step_scalar(tau)
        fine.step_scalar(tau)
    assert a.state() == b.state()
    assert a.substeps == 1
    assert abs(a.position_scalar() - fine.position_scalar()) < 2e-4


def test_elastic_joint_mode_has_the_analytic_frequency():
    pr = Joint1DOFParams(elastic=True, coulomb=0.0, viscous=0.0, joint_damping=0.0, substeps=10)
    plant = Joint1DOF(pr)
    plant.reset(0.0)
    plant.step_scalar(50.0)  # a kick on the motor, then free
    rel = []
    for _ in range(2000):
        plant.step_scalar(0.0)
        rel.append(plant.position_scalar() - plant.link_position)
    rel = np.asarray(rel)
    rel -= rel.mean()
    crossings = np.count_nonzero(np.signbit(rel[1:]) != np.signbit(rel[:-1]))
    f_measured = crossings / 2 / (len(rel) * DT)
    w = math.sqrt(pr.joint_stiffness * (1 / pr.motor_mass + 1 / pr.link_mass))
    assert f_measured == pytest.approx(w / (2 * math.pi), rel=0.02)


@pytest.mark.parametrize("env, p0", [(Wall(), -1e-5), (RubberSheet(), -0.14), (NoContact(), 0.0)])
def test_inlined_fast_step_equals_the_generic_step(env, p0):
    fast = Joint1DOF(environment=env)
    generic = Joint1DOF(environment=env)
    generic.step_scalar = generic._step_rigid  # the path with the environment's own force()
    assert fast.step_scalar.__name__ == "_step_inline"
    for plant in (fast, generic):
        plant.reset(p0)
    touched = False
    for k in range(3000):
        tau = -15.0 * math.sin(0.01 * k)
        fast.step_scalar(tau)
        generic.step_scalar(tau)
        assert fast.state() == generic.state()
        touched |= fast.f_env < 0.0
    assert touched or isinstance(env, NoContact)
