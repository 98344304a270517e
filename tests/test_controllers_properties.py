"""Properties of the six servos: |τ| ≤ F always, scalar path = array path, batches = lanes."""

from __future__ import annotations

import warnings

import hypothesis.extra.numpy as hnp
import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from controllers import VARIANTS, Gains, GainWarning, make_controller

RANGES = {  # generous but physical: gains and positions far beyond any real robot
    "K": (1e-3, 1e7),
    "B": (1e-3, 1e5),
    "L": (1e-3, 1e8),
    "M": (1e-3, 1e3),
    "H": (1e-6, 2.0),
    "J": (1e-9, 1.0),
    "F": (1e-6, 1e6),
}
POSITION = 1e6  # |p|, |p_d| up to 1000 km; see the note in test_tau_bounded_for_any_input


def _field(name, shape):
    """Zero (except F) or a value in the field's range.

    Nonzero gains start at 1e-3 (K, B, L, M): hypothesis otherwise finds K = B = 0 with a
    subnormal L, where B + KT + LT² underflows and (36e) overflows.
    """
    lo, hi = RANGES[name]
    elements = st.floats(lo, hi, allow_nan=False, allow_infinity=False)
    if name != "F":
        elements = st.one_of(st.just(0.0), elements)
    if shape == ():
        return elements
    return hnp.arrays(np.float64, shape, elements=elements)


@st.composite
def problems(draw):
    """(variant, gains, dt, state shape, p_d sequence, p sequence)."""
    variant = draw(st.sampled_from(VARIANTS))
    dof = draw(st.integers(1, 3))
    batch = draw(st.sampled_from([None, 1, 2, 5]))
    state = (dof,) if batch is None else (batch, dof)
    gain_shapes = [(), (dof,)] + ([(batch, 1), (batch, dof)] if batch else [])
    gshape = draw(st.sampled_from(gain_shapes))
    values = {n: draw(_field(n, gshape)) for n in RANGES}
    dt = draw(st.sampled_from([1e-4, 5e-4, 1e-3, 2e-3, 1e-2]))
    D = np.asarray(values["B"]) + np.asarray(values["K"]) * dt + np.asarray(values["L"]) * dt**2
    assume(np.all(D > 0))
    n = draw(st.integers(1, 25))
    pos = st.floats(-POSITION, POSITION, allow_nan=False, allow_infinity=False)
    p_d = draw(hnp.arrays(np.float64, (n, *state), elements=pos))
    p = draw(hnp.arrays(np.float64, (n, *state), elements=pos))
    return variant, values, dt, state, p_d, p


def _make(variant, values, dt, dof):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", GainWarning)
        return make_controller(variant, Gains(**values), dt=dt, dof=dof)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(problems())
def test_tau_bounded_for_any_input(problem):
    """|τ| ≤ F element-wise, τ finite, shape = state shape.

    Positions are bounded by 1e6 m: beyond about 1e300 the finite differences in (36b)
    overflow float64 (σ ~ J∇²e/T²), which is outside anything physical.
    """
    variant, values, dt, state, p_d, p = problem
    ctrl = _make(variant, values, dt, state[-1])
    ctrl.reset(p_d[0], p[0])
    F = np.broadcast_to(np.asarray(values["F"]), state)
    for x, y in zip(p_d, p):
        tau = ctrl.step(x, y)
        assert tau.shape == state
        assert np.all(np.isfinite(tau))
        assert np.all(np.abs(tau) <= F)


@settings(max_examples=200, deadline=None)
@given(
    st.sampled_from(VARIANTS),
    st.fixed_dictionaries({n: _field(n, ()) for n in RANGES}),
    st.lists(
        st.tuples(st.floats(-1e3, 1e3), st.floats(-1e3, 1e3)),
        min_size=1,
        max_size=30,
    ),
)
def test_tau_bounded_step_scalar(variant, values, seq):
    assume(values["B"] + values["K"] * 1e-3 + values["L"] * 1e-6 > 0)
    ctrl = _make(variant, values, 1e-3, 1)
    ctrl.reset([seq[0][0]], [seq[0][1]])
    for x, y in seq:
        tau = ctrl.step_scalar(x, y)
        assert isinstance(tau, float)
        assert abs(tau) <= values["F"]


# ---------------------------------------------------------------------------------------
# step_scalar == step for one lane
# ---------------------------------------------------------------------------------------


def _inputs(seed, n=400):
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 1e-3
    p_d = 3e-3 * np.sin(2 * np.pi * 1.3 * t) + np.where((t > 0.1) & (t < 0.15), 0.02, 0.0)
    p_d[250:270] -= 0.03
    p = 3e-3 * np.sin(2 * np.pi * 1.3 * t - 0.3) + rng.normal(0, 1e-6, n)
    return p_d, p


@pytest.mark.parametrize("variant", VARIANTS)
def test_step_scalar_equals_step(variant):
    g = Gains(K=60000.0, B=1000.0, L=90000.0, M=10.0, H=0.4, J=0.04, F=20.0)
    p_d, p = _inputs(1)
    arr = make_controller(variant, g, 1e-3, 1)
    sca = make_controller(variant, g, 1e-3, 1)
    arr.reset([p_d[0] + 1e-4], [p[0]])  # e(0) ≠ 0 too
    sca.reset([p_d[0] + 1e-4], [p[0]])
    t_arr, t_sca, s_arr, s_sca = [], [], [], []
    for x, y in zip(p_d, p):
        t_arr.append(float(arr.step(np.array([x]), np.array([y]))[0]))
        s_arr.append(float(arr.sigma[0]))
        t_sca.append(sca.step_scalar(float(x), float(y)))
        s_sca.append(sca.sigma_scalar)
    t_arr, t_sca = np.array(t_arr), np.array(t_sca)
    assert np.sum(np.abs(t_arr) == 20.0) > 10 and np.sum(np.abs(t_arr) < 19.0) > 10
    np.testing.assert_allclose(t_sca, t_arr, rtol=1e-12, atol=1e-12 * g.F)
    np.testing.assert_allclose(s_sca, s_arr, rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("variant", VARIANTS)
def test_tau_star_reported_and_saturated(variant):
    """``tau_star`` is the unsaturated (36c)/(7) value and τ = F sat(τ*/F) (36d)."""
    g = Gains(F=5.0)
    p_d, p = _inputs(2)
    ctrl = make_controller(variant, g, 1e-3, 1)
    ctrl.reset([p_d[0]], [p[0]])
    n_sat = 0
    for x, y in zip(p_d, p):
        tau = float(ctrl.step(np.array([x]), np.array([y]))[0])
        ts = float(ctrl.tau_star[0])
        assert tau == min(max(ts, -5.0), 5.0)
        n_sat += abs(ts) > 5.0
    assert n_sat > 10


# ---------------------------------------------------------------------------------------
# Batches: rows = lanes run alone; per-joint gains = joints run alone
# ---------------------------------------------------------------------------------------


def _random_gain_rows(rng, n):
    H = rng.uniform(0.05, 1.0, (n, 1))
    return dict(
        K=10 ** rng.uniform(3, 6, (n, 1)),
        B=10 ** rng.uniform(1, 4, (n, 1)),
        L=10 ** rng.uniform(2, 6, (n, 1)),
        M=rng.uniform(0.0, 20.0, (n, 1)),
        H=H,
        J=rng.uniform(0.0, 0.25, (n, 1)) * H**2,
        F=rng.uniform(1.0, 50.0, (n, 1)),
    )


@pytest.mark.parametrize("variant", VARIANTS)
def test_batch_of_10k_parameter_sets_equals_each_alone(variant):
    n_lanes, n_steps = 10_000, 60
    rng = np.random.default_rng(4)
    rows = _random_gain_rows(rng, n_lanes)
    ctrl = make_controller(variant, Gains(**rows), 1e-3, 1)
    p_d, p = _inputs(3, n_steps)
    offsets = rng.normal(0, 5e-3, (n_lanes, 1))  # each lane its own trajectory
    P_d = p_d[:, None, None] + offsets
    P = np.broadcast_to(p[:, None, None], P_d.shape)
    ctrl.reset(P_d[0], P[0])
    taus = np.empty((n_steps, n_lanes, 1))
    for k in range(n_steps):
        taus[k] = ctrl.step(P_d[k], P[k])  # one call steps all 10⁴ lanes
    assert ctrl.tau_star.shape == (n_lanes, 1)
    sat = np.abs(taus) >= rows["F"][None] * (1 - 1e-12)
    assert 0.05 < sat.mean() < 0.95
    for i in [0, n_lanes - 1, *rng.choice(n_lanes, 20, replace=False)]:
        g = Gains(**{n: float(v[i, 0]) for n, v in rows.items()})
        alone = make_controller(variant, g, 1e-3, 1)
        alone.reset(P_d[0, i], P[0, i])
        single = np.array([alone.step(P_d[k, i], P[k, i])[0] for k in range(n_steps)])
        np.testing.assert_allclose(taus[:, i, 0], single, rtol=1e-12, atol=1e-12 * g.F)
    # Every row, by row independence: a shuffled batch gives the shuffled τ, bit for bit.
    perm = rng.permutation(n_lanes)
    shuffled = make_controller(variant, Gains(**{n: v[perm] for n, v in rows.items()}), 1e-3, 1)
    shuffled.reset(P_d[0][perm], P[0][perm])
    for k in range(n_steps):
        np.testing.assert_array_equal(shuffled.step(P_d[k][perm], P[k][perm]), taus[k][perm])


@pytest.mark.parametrize("variant", ["psmc2+aff", "psmc", "spid+aff"])
def test_per_joint_gains_equal_joints_alone(variant):
    gains = Gains(
        K=np.array([6e4, 3e4, 1e4]),
        B=np.array([1000.0, 500.0, 200.0]),
        L=np.array([9e4, 5e4, 1e4]),
        M=np.array([10.0, 2.0, 0.5]),
        H=np.array([0.4, 0.2, 0.2]),
        J=np.array([0.04, 0.01, 0.0]),
        F=np.array([20.0, 10.0, 5.0]),
    )
    p_d, p = _inputs(5, 300)
    P_d = np.stack([p_d, 0.5 * p_d, -p_d], axis=1)
    P = np.stack([p, 0.5 * p, -p], axis=1)
    ctrl = make_controller(variant, gains, 1e-3, 3)
    ctrl.reset(P_d[0], P[0])
    taus = np.array([ctrl.step(P_d[k], P[k]) for k in range(len(p))])
    for j in range(3):
        g = Gains(**{n: float(v[j]) for n, v in gains.as_dict().items()})
        alone = make_controller(variant, g, 1e-3, 1)
        alone.reset(P_d[0, j : j + 1], P[0, j : j + 1])
        single = np.array(
            [alone.step(P_d[k, j : j + 1], P[k, j : j + 1])[0] for k in range(len(p))]
        )
        np.testing.assert_allclose(taus[:, j], single, rtol=1e-12, atol=1e-12 * g.F)
        assert np.max(np.abs(single)) == pytest.approx(float(gains.F[j]))


def test_gains_that_do_not_fit_the_state_are_refused():
    ctrl = make_controller("psmc2+aff", Gains(), 1e-3, 2)
    ctrl.reset(np.zeros((4, 2)), np.zeros((4, 2)))
    with pytest.raises(ValueError, match="does not broadcast"):
        ctrl.gains = Gains(K=np.ones((3, 1)))
    with pytest.raises(ValueError, match="does not broadcast"):
        make_controller("spid", Gains(F=np.ones(3)), 1e-3, 2)


@pytest.mark.parametrize("variant", VARIANTS)
def test_caller_may_reuse_its_input_buffers(variant):
    """The servo keeps p_d as history; a caller that refills one buffer must not corrupt it."""
    fresh = make_controller(variant, Gains(), 1e-3, 1)
    reused = make_controller(variant, Gains(), 1e-3, 1)
    buf_pd, buf_p = np.zeros(1), np.zeros(1)
    for k in range(50):
        x, y = 1e-3 * np.sin(0.1 * k), 2e-4 * np.sin(0.07 * k)
        buf_pd[0], buf_p[0] = x, y
        t_reused = float(reused.step(buf_pd, buf_p)[0])
        t_fresh = float(fresh.step(np.array([x]), np.array([y]))[0])
        assert t_reused == t_fresh, k
