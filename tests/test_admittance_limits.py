"""Limits on the virtual object's own state (controllers.admittance; not in the paper).

Inside the limits the object is the paper's (40) exactly; at a limit it stops as at an
inelastic end stop (outward velocity zeroed), never goes beyond, and stores nothing, so a
force pointing back moves it off the limit at once."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from app.run.fast1dof import fused_reason
from controllers import Admittance, GainError, Gains, make_controller
from plants.joint1dof import Joint1DOF

DT = 1e-3


def paper_40(m, b, dt, p0, v0, forces, f_d=0.0):
    """(40) written out again (corrected a), one sample at a time: (p_d, v_d) rows."""
    p, v, out = p0, v0, []
    for f in forces:
        v = (m * v - dt * (f - f_d)) / (m + b * dt)
        p = p + dt * v
        out.append((p, v))
    return np.array(out)


def trajectory(adm, forces, f_d=0.0, scalar=False):
    rows = []
    for f in forces:
        if scalar:
            p = adm.step_scalar(float(f), f_d)
            rows.append((p, adm.state_scalar[1]))
        else:
            p = adm.step(np.atleast_1d(f), f_d)
            rows.append((p[0], adm.v_d[0]))
    return np.array(rows)


@pytest.mark.parametrize("scalar", [False, True], ids=["step", "step_scalar"])
def test_inside_the_limits_it_is_the_paper_40_bit_for_bit(scalar):
    rng = np.random.default_rng(3)
    forces = rng.normal(0.0, 0.5, 3000)
    m, b = 0.3, 0.3
    free = Admittance(m, b, DT)
    limited = Admittance(m, b, DT, lower=-50.0, upper=50.0, v_max=100.0)
    for adm in (free, limited):
        adm.reset([0.1], v_d0=0.02)
    a = trajectory(free, forces, scalar=scalar)
    c = trajectory(limited, forces, scalar=scalar)
    assert np.array_equal(a, c)  # the same operations: identical, not just close
    ref = paper_40(m, b, DT, 0.1, 0.02, forces)
    np.testing.assert_allclose(c, ref, rtol=1e-12, atol=1e-15)
    assert np.abs(c[:, 0]).max() < 50.0 and np.abs(c[:, 1]).max() < 100.0  # never reached
    assert np.ptp(c[:, 0]) > 0.05


@settings(max_examples=60, deadline=None)
@given(
    forces=st.lists(st.floats(-500.0, 500.0), min_size=1, max_size=300),
    lo=st.floats(-2.0, 0.0),
    width=st.floats(0.0, 3.0),
    v_max=st.floats(0.01, 20.0),
    m=st.floats(0.05, 5.0),
    b=st.floats(0.0, 5.0),
    scalar=st.booleans(),
)
def test_never_beyond_the_limits(forces, lo, width, v_max, m, b, scalar):
    hi = lo + width
    adm = Admittance(m, b, DT, lower=lo, upper=hi, v_max=v_max)
    adm.reset([0.5 * (lo + hi)])
    traj = trajectory(adm, forces, scalar=scalar)
    assert np.all(traj[:, 0] >= lo) and np.all(traj[:, 0] <= hi)
    assert np.all(np.abs(traj[:, 1]) <= v_max)
    at_hi, at_lo = traj[:, 0] == hi, traj[:, 0] == lo
    assert np.all(traj[at_hi & ~at_lo, 1] <= 0.0)  # no velocity left pointing outward
    assert np.all(traj[at_lo & ~at_hi, 1] >= 0.0)


@pytest.mark.parametrize("scalar", [False, True], ids=["step", "step_scalar"])
def test_no_windup_after_release_it_comes_back_at_once(scalar):
    """Pushed against the upper limit for 3 s, then pulled back: from the first sample on
    it moves exactly like an object that starts at rest on the limit (nothing stored)."""
    m, b, hi = 0.3, 0.3, 1.0
    adm = Admittance(m, b, DT, lower=-1.0, upper=hi)
    adm.reset([0.0])
    push = trajectory(adm, np.full(3000, -5.0), scalar=scalar)  # f < 0 drives p_d up
    assert push[-1, 0] == hi and push[-1, 1] == 0.0
    unlimited = paper_40(m, b, DT, 0.0, 0.0, np.full(3000, -5.0))
    assert unlimited[-1, 0] > 30.0  # what the paper's (40) would have stored
    back = trajectory(adm, np.full(500, 0.2), scalar=scalar)
    fresh = paper_40(m, b, DT, hi, 0.0, np.full(500, 0.2))
    np.testing.assert_allclose(back, fresh, rtol=1e-12, atol=1e-15)
    assert back[0, 0] < hi and np.all(np.diff(back[:, 0]) < 0)
    # released (f = 0) on the limit it stays there, at rest: no spring pushes it anywhere
    adm.reset([0.0])
    trajectory(adm, np.full(3000, -5.0), scalar=scalar)
    rest = trajectory(adm, np.zeros(100), scalar=scalar)
    assert np.all(rest[:, 0] == hi) and np.all(rest[:, 1] == 0.0)


def test_speed_limit_then_position_limit_per_joint():
    adm = Admittance(np.array([1.0, 1.0, 1.0]), 0.0, DT, dof=3, lower=[-np.inf, -0.5, -1.0],
                     upper=[np.inf, 0.5, 1.0], v_max=[np.inf, 2.0, 1.0])
    adm.reset(np.zeros(3))
    f = np.array([-10.0, -10.0, 10.0])
    P = np.array([adm.step(f).copy() for _ in range(2000)])
    # joint 1 unlimited: the pure mass of (40), v(k) = 10 k T
    k = np.arange(1, 2001)
    np.testing.assert_allclose(P[:, 0], DT**2 * 10.0 * k * (k + 1) / 2, rtol=1e-10)
    assert P[:, 1].max() == 0.5 and adm.v_d[1] == 0.0
    assert P[:, 2].min() == -1.0 and adm.v_d[2] == 0.0
    v2 = np.diff(P[:, 2]) / DT
    assert np.all(np.abs(v2) <= 1.0 + 1e-9) and np.isclose(v2[500], -1.0)


def test_batch_state_takes_per_dof_limits():
    adm = Admittance(1.0, 1.0, DT, dof=2, upper=[0.1, 0.2])
    adm.reset(np.zeros((4, 2)))
    for _ in range(2000):
        out = adm.step(np.full((4, 2), -20.0))
    assert out.shape == (4, 2)
    np.testing.assert_array_equal(out, np.tile([0.1, 0.2], (4, 1)))


@pytest.mark.parametrize("kwargs, text", [
    (dict(lower=1.0, upper=0.0), "lower limit above upper"),
    (dict(v_max=0.0), "v_max"),
    (dict(upper=math.nan), "NaN"),
    (dict(lower=[0.0, 1.0]), "lower"),
])
def test_bad_limits_are_refused(kwargs, text):
    with pytest.raises(GainError, match=text):
        Admittance(1.0, 1.0, DT, dof=3, **kwargs)


def test_default_is_unlimited_and_the_1dof_lanes_keep_the_fused_kernel():
    adm = Admittance(1.0, 1.0, DT)
    assert not adm.has_position_limits and not adm.has_speed_limit
    adm.reset([0.0])
    plant = Joint1DOF()
    servo = make_controller("psmc2+aff", Gains(), DT, 1)
    servo.reset([0.0], [0.0])
    assert fused_reason(servo, adm, plant) is None
    adm.set_limits(upper=1.0)
    assert "limits" in fused_reason(servo, adm, plant)
