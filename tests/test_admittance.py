"""The virtual object (6), m p̈_d = −b ṗ_d − f + f_d, by backward Euler (corrected (40))."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controllers import Admittance, GainError


def analytic(t, m, b, c, p0=0.0):
    """p(t) of m p̈ + b ṗ = c from rest at p0 (c = f_d − f constant)."""
    if b == 0.0:
        return p0 + 0.5 * c / m * t**2
    tau = m / b
    return p0 + (c / b) * (t - tau * (1.0 - np.exp(-t / tau)))


def run(adm, f, f_d, n, scalar=False):
    if scalar:
        return np.array([adm.step_scalar(f, f_d) for _ in range(n)])
    return np.array([adm.step(np.array([f]), f_d)[0] for _ in range(n)])


@pytest.mark.parametrize("m,b", [(1.0, 1.0), (5.0, 5.0), (2.0, 20.0)])
def test_converges_to_analytic_with_first_order(m, b):
    f, f_d, p0, duration = -3.0, -8.0, 0.1, 2.0  # c = f_d - f = -5 N
    errors = []
    for dt in (1e-3, 5e-4, 2.5e-4):
        adm = Admittance(m, b, dt=dt, dof=1)
        adm.reset([p0])
        n = round(duration / dt)
        p = run(adm, f, f_d, n)
        t = dt * np.arange(1, n + 1)
        errors.append(np.max(np.abs(p - analytic(t, m, b, f_d - f, p0))))
    scale = np.max(np.abs(analytic(np.array([duration]), m, b, f_d - f, p0) - p0))
    assert errors[0] < 2e-3 * scale  # small at dt = 1 ms
    for coarse, fine in zip(errors, errors[1:]):
        assert 1.8 < coarse / fine < 2.2  # first order: halving dt halves the error


def test_pure_mass_is_exact_sum():
    """b = 0: v(k) = kTc/m exactly and p(k) = p0 + T²c/m·k(k+1)/2."""
    m, c, dt, n = 2.0, 3.0, 1e-3, 1000
    adm = Admittance(m, 0.0, dt=dt)
    adm.reset([0.5])
    p = run(adm, 0.0, c, n)
    k = np.arange(1, n + 1)
    np.testing.assert_allclose(p, 0.5 + dt**2 * c / m * k * (k + 1) / 2, rtol=1e-12)
    assert adm.v_d[0] == pytest.approx(n * dt * c / m, rel=1e-12)


def independent_backward_euler(m, b, dt, p0, v0, forces, f_d):
    """x(k) = (I − T A)⁻¹ (x(k−1) + T B u(k)), x = (p_d, v_d), by a linear solve."""
    A = np.array([[0.0, 1.0], [0.0, -b / m]])
    Bu = np.array([0.0, 1.0 / m])
    lhs = np.eye(2) - dt * A
    x = np.array([p0, v0])
    out = []
    for f in forces:
        x = np.linalg.solve(lhs, x + dt * Bu * (f_d - f))
        out.append(x.copy())
    return np.array(out)


@pytest.mark.parametrize("scalar", [False, True], ids=["step", "step_scalar"])
def test_equals_independent_backward_euler(scalar):
    rng = np.random.default_rng(0)
    m, b, dt = 1.7, 3.1, 1e-3
    forces = rng.normal(-4.0, 2.0, 800)
    ref = independent_backward_euler(m, b, dt, 0.2, 0.05, forces, -5.0)
    adm = Admittance(m, b, dt=dt)
    adm.reset([0.2], v_d0=0.05)
    if scalar:
        got = np.array([[adm.step_scalar(f, -5.0), adm.state_scalar[1]] for f in forces])
    else:
        got = np.array([[adm.step(np.array([f]), -5.0)[0], adm.v_d[0]] for f in forces])
    np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-14)
    assert np.ptp(ref[:, 0]) > 0.01  # a real trajectory, not a constant


def test_sign_pushing_environment_drives_p_d_up():
    """f < 0 (robot pushes the environment on the negative side) with f_d = 0: p_d rises."""
    adm = Admittance(1.0, 1.0, dt=1e-3)
    adm.reset([0.0])
    p = run(adm, -2.0, 0.0, 500)
    assert np.all(np.diff(p) > 0) and p[-1] > 0.05
    adm.reset([0.0])
    p = run(adm, -3.0, -8.0, 500)  # f_d more negative than f: pushes further down
    assert np.all(np.diff(p) < 0)
    adm.reset([0.0])
    assert np.all(run(adm, -5.0, -5.0, 100) == 0.0)  # f = f_d: at rest stays at rest


def test_steady_velocity_is_c_over_b():
    adm = Admittance(2.0, 4.0, dt=1e-3)
    adm.reset([0.0])
    run(adm, 0.0, 6.0, 20000)
    assert adm.v_d[0] == pytest.approx(6.0 / 4.0, rel=1e-9)


def test_batch_and_per_joint_parameters():
    dt, n = 1e-3, 300
    m = np.array([1.0, 5.0, 0.3])
    b = np.array([1.0, 5.0, 30.0])
    adm = Admittance(m, b, dt=dt, dof=3)
    adm.reset(np.zeros(3))
    f = np.array([-2.0, 1.0, 4.0])
    f_d = np.array([-3.0, 0.0, 1.0])
    P = np.array([adm.step(f, f_d).copy() for _ in range(n)])
    for j in range(3):
        single = Admittance(float(m[j]), float(b[j]), dt=dt)
        single.reset([0.0])
        np.testing.assert_allclose(P[:, j], run(single, f[j], f_d[j], n), rtol=1e-13)
    # Batch of lanes: per-row m, b of shape (batch, 1), two joints per lane.
    rows = 1000
    rng = np.random.default_rng(1)
    mb, bb = rng.uniform(0.5, 5.0, (rows, 1)), rng.uniform(0.0, 10.0, (rows, 1))
    adm = Admittance(mb, bb, dt=dt, dof=2)
    adm.reset(np.zeros((rows, 2)))
    fb = rng.normal(0.0, 3.0, (rows, 2))
    for _ in range(n):
        out = adm.step(fb, 0.0)
    assert out.shape == (rows, 2)
    for i in rng.choice(rows, 5, replace=False):
        for j in range(2):
            t = n * dt
            want = analytic(t, float(mb[i, 0]), float(bb[i, 0]), -float(fb[i, j]))
            assert out[i, j] == pytest.approx(want, rel=2e-3, abs=1e-9)


def test_set_params_keeps_velocity():
    adm = Admittance(1.0, 1.0, dt=1e-3)
    adm.reset([0.0])
    run(adm, -1.0, 0.0, 200)
    p_before, v_before = float(adm.p_d[0]), float(adm.v_d[0])
    adm.set_params(4.0, 0.0)
    p = float(adm.step(np.array([0.0]), 0.0)[0])  # no force, no damping: coasts
    assert float(adm.v_d[0]) == pytest.approx(v_before, rel=1e-15)
    assert p == pytest.approx(p_before + 1e-3 * v_before, rel=1e-15)
    # The scalar path sees the new parameters too.
    adm.reset([0.0])
    adm.set_params(2.0, 0.0)
    assert adm.step_scalar(0.0, 2.0) == pytest.approx(1e-3 * 1e-3 * 2.0 / 2.0, rel=1e-12)


@pytest.mark.parametrize(
    "m,b,field,rng_text",
    [
        (0.0, 1.0, "m", "(0, inf)"),
        (-1.0, 1.0, "m", "(0, inf)"),
        (1.0, -0.1, "b", "[0, inf)"),
        (math.nan, 1.0, "m", "(0, inf)"),
        (1.0, math.inf, "b", "[0, inf)"),
    ],
)
def test_bad_parameters_raise(m, b, field, rng_text):
    with pytest.raises(GainError) as exc:
        Admittance(m, b, dt=1e-3)
    msg = str(exc.value)
    assert msg.startswith(field) and rng_text in msg
    adm = Admittance(1.0, 1.0)
    with pytest.raises(GainError):
        adm.set_params(m, b)
    assert (adm.m, adm.b) == (1.0, 1.0)


def test_parameters_that_do_not_fit_the_state_are_refused():
    adm = Admittance(1.0, 1.0, dt=1e-3, dof=2)
    adm.reset(np.zeros((3, 2)))
    with pytest.raises(GainError, match="does not fit"):
        adm.set_params(np.ones((4, 1)), 1.0)
    with pytest.raises(ValueError, match="shape"):
        adm.reset(np.zeros(3))
