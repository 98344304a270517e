"""PSMC2 (36) against an independent solution of the backward-Euler form of (26).

The reference below does not use ``controllers``' coefficients (31)-(34) or (36e). It
writes the backward-Euler discretisation of the differential-algebraic law (26),

    (26a)  τ(k) = M∇²p_d/T² + B∇²a/T² + K∇a/T + L a(k)
    (26b)  τ(k) ∈ F sgn(σ(k) − (∇a/T + H∇²a/T² + J∇³a/T³)),
           σ(k) = e + H∇e/T + J∇²e/T²,  e = p_d − p,

and finds the unknown a(k), as its increment ∇a(k), with a scalar root finder (brentq).
The set-valued inclusion 0 ∈ τ_pid(a) − F sgn(h(a)), with τ_pid increasing and h
decreasing in a, has the same root as the continuous, strictly increasing function
median(τ_pid(a) − F, τ_pid(a) + F, −c·h(a)) for any c > 0 (each branch of the median
is one case of the sgn), so brentq solves (26b) exactly, saturated or not.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import brentq

from controllers import VARIANTS, Gains, GainWarning, make_controller, psmc2_coefficients

# ---------------------------------------------------------------------------------------
# Independent reference: backward Euler of (26), solved for a(k) by brentq.
# ---------------------------------------------------------------------------------------


class ReferencePSMC2:
    """Backward Euler of (26) solved by root finding; plain floats, one lane."""

    def __init__(self, K, B, L, M, H, J, F, T):
        self.T = T
        self.set_gains(K, B, L, M, H, J, F)

    def set_gains(self, K, B, L, M, H, J, F):
        self.K, self.B, self.L, self.M, self.H, self.J, self.F = K, B, L, M, H, J, F

    def reset(self, p_d0, p0):
        e0 = p_d0 - p0
        self.a = [0.0, 0.0, 0.0]  # a(k-1), a(k-2), a(k-3): at rest (docs/errata.md)
        self.pd = [p_d0, p_d0]
        self.e = [e0, e0]

    def step(self, p_d, p):
        K, B, L, M, H, J, F, T = self.K, self.B, self.L, self.M, self.H, self.J, self.F, self.T
        a1, a2, a3 = self.a
        pd1, pd2 = self.pd
        e1, e2 = self.e
        e = p_d - p
        acc_d = (p_d - 2 * pd1 + pd2) / T**2
        sigma = e + H * (e - e1) / T + J * (e - 2 * e1 + e2) / T**2

        # Unknown: the increment d = ∇a(k) = a(k) − a(k−1). Solving for the small d rather
        # than for a keeps brentq's relative tolerance from limiting τ's accuracy.
        da1 = a1 - a2  # ∇a(k−1)
        dda1 = a1 - 2 * a2 + a3  # ∇²a(k−1)

        def tau_pid(d):  # (26a), backward Euler
            return M * acc_d + B * (d - da1) / T**2 + K * d / T + L * (a1 + d)

        def h(d):  # argument of sgn in (26b), backward Euler
            d2 = (d - da1) / T**2
            d3 = (d - da1 - dda1) / T**3  # ∇³a(k) = ∇²a(k) − ∇²a(k−1)
            return sigma - (d / T + H * d2 + J * d3)

        # Scale c only conditions the root search; any c > 0 gives the same root.
        c = ((B + K * T + L * T * T) / T**2) / ((T * T + H * T + J) / T**3)

        def r(d):
            tp = tau_pid(d)
            return sorted((tp - F, tp + F, -c * h(d)))[1]

        step = max(abs(da1), 1e-15)
        lo, hi = da1 - step, da1 + step
        while r(lo) > 0:
            lo -= (hi - lo) * 2
        while r(hi) < 0:
            hi += (hi - lo) * 2
        d = brentq(r, lo, hi, xtol=1e-300, rtol=4 * np.finfo(float).eps, maxiter=500)
        tau = tau_pid(d)
        a = a1 + d
        # Size of the terms that cancel in τ: float rounding is relative to this, not to τ.
        self.term_scale = abs(M * acc_d) + abs(B * (d - da1) / T**2) + abs(K * d / T) + abs(L * a)
        self.a = [a, a1, a2]
        self.pd = [p_d, pd1]
        self.e = [e, e1]
        self.sigma = sigma
        self.h = h(d)
        return tau, a


class ReferenceSPID:
    """Saturated PID (7), clipped, discrete form of docs/errata.md; plain floats."""

    def __init__(self, K, B, L, M, F, T):
        self.K, self.B, self.L, self.M, self.F, self.T = K, B, L, M, F, T

    def reset(self, p_d0, p0):
        self.pd = [p_d0, p_d0]
        self.e1 = p_d0 - p0
        self.integral = 0.0

    def step(self, p_d, p):
        T = self.T
        e = p_d - p
        self.integral += T * e
        u = (
            self.M * (p_d - 2 * self.pd[0] + self.pd[1]) / T**2
            + self.B * (e - self.e1) / T
            + self.K * e
            + self.L * self.integral
        )
        self.pd = [p_d, self.pd[0]]
        self.e1 = e
        return min(max(u, -self.F), self.F)


# ---------------------------------------------------------------------------------------
# Input generators
# ---------------------------------------------------------------------------------------


def random_gains(rng: np.random.Generator) -> dict:
    H = float(rng.uniform(0.0, 1.0)) if rng.random() > 0.1 else 0.0
    J = float(rng.uniform(0.0, 0.3 * H * H)) if rng.random() > 0.15 else 0.0
    return dict(
        K=float(10 ** rng.uniform(2, 6)),
        B=float(10 ** rng.uniform(0, 4)),
        L=float(10 ** rng.uniform(0, 6)) if rng.random() > 0.1 else 0.0,
        M=float(rng.uniform(0.0, 20.0)),
        H=H,
        J=J,
        F=float(10 ** rng.uniform(0, 2)),
    )


def random_inputs(rng: np.random.Generator, n: int, T: float) -> tuple[np.ndarray, np.ndarray]:
    """p_d, p sequences: smooth motion, a lagging p, and large error steps both ways."""
    t = np.arange(n) * T
    w = 2 * np.pi * rng.uniform(0.5, 3)
    p_d = 2e-3 * np.sin(w * t) + 1e-3 * np.sin(3.1 * w * t + rng.uniform(0, 6))
    p = 2e-3 * np.sin(w * t - 0.2) + rng.normal(0, 1e-9, n)
    # Large error segments of both signs (saturate +F and -F), then quiet again.
    for start, amp in ((n // 5, 0.05), (2 * n // 5, -0.08), (3 * n // 5, 0.2), (4 * n // 5, -0.03)):
        p_d[start : start + n // 20] += amp
    return p_d, p


def run_ref(ref, p_d, p, sync=None):
    """Run the reference; with ``sync`` (a sequence of a(k)), re-seed its proxy history
    from it after every step, so that each step is the exact solution of (27) from the
    same past as the controller's (no accumulated rounding)."""
    ref.reset(p_d[0], p[0])
    taus, props = [], []
    for k, (x, y) in enumerate(zip(p_d, p)):
        tau, a = ref.step(float(x), float(y))
        taus.append(tau)
        props.append(a)
        if sync is not None:
            ref.a = [float(sync[k - i]) if k >= i else 0.0 for i in range(3)]
    return np.array(taus), np.array(props)


def run_ctrl(ctrl, p_d, p, scalar=False):
    ctrl.reset(np.array([p_d[0]]), np.array([p[0]]))
    taus, props = [], []
    for x, y in zip(p_d, p):
        if scalar:
            taus.append(ctrl.step_scalar(float(x), float(y)))
            props.append(ctrl._s[0])
        else:
            taus.append(float(ctrl.step(np.array([x]), np.array([y]))[0]))
            props.append(float(ctrl.proxy_state()[0]))
    return np.array(taus), np.array(props)


# ---------------------------------------------------------------------------------------
# (36) == backward Euler of (26), through saturation
# ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", range(8))
@pytest.mark.parametrize("scalar", [False, True], ids=["step", "step_scalar"])
def test_psmc2_matches_root_found_backward_euler(seed, scalar):
    rng = np.random.default_rng(seed)
    g = random_gains(rng)
    T = float(rng.choice([5e-4, 1e-3, 2e-3]))
    n = 600
    p_d, p = random_inputs(rng, n, T)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", GainWarning)
        ctrl = make_controller("psmc2+aff", Gains(**g), dt=T, dof=1)
    tau, a = run_ctrl(ctrl, p_d, p, scalar=scalar)
    tau_ref, a_ref = run_ref(ReferencePSMC2(T=T, **g), p_d, p)

    F = g["F"]
    # The run must cover both saturations and the unsaturated (sliding) mode.
    assert np.sum(tau_ref >= F * (1 - 1e-12)) > 5
    assert np.sum(tau_ref <= -F * (1 - 1e-12)) > 5
    assert np.sum(np.abs(tau_ref) < 0.99 * F) > 20
    np.testing.assert_allclose(tau, tau_ref, rtol=0, atol=1e-9 * F)
    np.testing.assert_allclose(a, a_ref, rtol=0, atol=1e-9 * np.max(np.abs(a_ref)))
    # Step by step from the controller's own past: much tighter.
    tau_1, a_1 = run_ref(ReferencePSMC2(T=T, **g), p_d, p, sync=a)
    np.testing.assert_allclose(tau, tau_1, rtol=0, atol=1e-9 * F)
    np.testing.assert_allclose(a, a_1, rtol=1e-12, atol=1e-12 * np.max(np.abs(a_ref)))


def test_psmc_reference_with_default_gains_through_saturation():
    """Paper's default gains (Sec. V-A) and 5 mm steps: saturates both ways, then slides.

    Run twice: the reference with its own state (rounding may accumulate through the
    stiff proxy dynamics, dτ/da = (B+KT+LT²)/T² ≈ 1e9 N/m) and re-synchronised on the
    controller's a(k) after every step (the per-step solution of (27), tight).
    """
    g = dict(K=60000.0, B=1000.0, L=90000.0, M=10.0, H=0.4, J=0.04, F=20.0)
    T = 1e-3
    n = 1500
    p_d = np.where(np.arange(n) > 50, 5e-3, 0.0)
    p_d[800:] = -3e-3
    p = 0.5 * p_d + 1e-3 * np.sin(np.arange(n) * 0.01)
    tau, a = run_ctrl(make_controller("psmc2+aff", Gains(**g), T, 1), p_d, p)
    tau_ref, a_ref = run_ref(ReferencePSMC2(T=T, **g), p_d, p)
    assert tau_ref.max() == pytest.approx(20.0) and tau_ref.min() == pytest.approx(-20.0)
    assert np.sum(np.abs(tau_ref) < 19.0) > 500
    np.testing.assert_allclose(tau, tau_ref, rtol=0, atol=1e-8 * 20.0)
    np.testing.assert_allclose(a, a_ref, rtol=0, atol=1e-9 * np.max(np.abs(a_ref)))

    tau_1, _ = run_ref(ReferencePSMC2(T=T, **g), p_d, p, sync=a)
    np.testing.assert_allclose(tau, tau_1, rtol=0, atol=1e-10 * 20.0)


def test_reference_satisfies_the_sgn_inclusion():
    """The reference itself solves (26b): unsaturated ⇒ h = 0, saturated ⇒ sign(h) = sign(τ)."""
    rng = np.random.default_rng(11)
    g = random_gains(rng)
    ref = ReferencePSMC2(T=1e-3, **g)
    p_d, p = random_inputs(rng, 400, 1e-3)
    ref.reset(p_d[0], p[0])
    F = g["F"]
    n_sat = 0
    for x, y in zip(p_d, p):
        tau, _ = ref.step(x, y)
        assert abs(tau) <= F * (1 + 1e-9)
        if abs(tau) < F * (1 - 1e-9):
            assert abs(ref.h) <= 1e-9 * max(1.0, abs(ref.sigma))
        else:
            n_sat += 1
            assert ref.h * tau >= -1e-9 * max(1.0, abs(ref.sigma)) * F
    assert n_sat > 0


def test_coefficients_match_an_independent_expansion():
    """(31)-(34): expand (26) to τ* = τ_f + Cs σ + C1 a1 − C2 a2 + C3 a3 by linear algebra.

    In the unsaturated case (26b) gives h(a) = 0, i.e. a(k) = (σ + α1 a1 − α2 a2 + α3 a3)/α0,
    and substituting into (26a) gives τ*. We read the coefficients off numerically by
    evaluating that map on unit vectors.
    """
    rng = np.random.default_rng(3)
    for _ in range(20):
        K, B, L = 10 ** rng.uniform(2, 6), 10 ** rng.uniform(0, 4), 10 ** rng.uniform(0, 6)
        H, J, T = rng.uniform(0, 1), rng.uniform(0, 0.1), rng.choice([1e-4, 1e-3, 1e-2])

        def tau_star(sigma, a1, a2, a3):
            # h(a) = sigma - s(a) is affine in a: solve s(a) = sigma exactly.
            def s(a):
                d3 = (a - 3 * a1 + 3 * a2 - a3) / T**3
                return (a - a1) / T + H * (a - 2 * a1 + a2) / T**2 + J * d3

            s0, s1 = s(0.0), s(1.0)
            a = (sigma - s0) / (s1 - s0)
            return B * (a - 2 * a1 + a2) / T**2 + K * (a - a1) / T + L * a

        Cs, C1, C2, C3, D = psmc2_coefficients(K, B, L, H, J, T)
        got = np.array([Cs, C1, -C2, C3])
        want = np.array([tau_star(*v) for v in np.eye(4)])
        np.testing.assert_allclose(got, want, rtol=1e-9)
        assert D == pytest.approx(B + K * T + L * T * T, rel=1e-15)


# ---------------------------------------------------------------------------------------
# SPID against its reference
# ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("variant", ["spid+aff", "spid"])
@pytest.mark.parametrize("scalar", [False, True], ids=["step", "step_scalar"])
def test_spid_matches_reference(variant, scalar):
    rng = np.random.default_rng(5)
    g = random_gains(rng)
    T = 1e-3
    p_d, p = random_inputs(rng, 500, T)
    ctrl = make_controller(variant, Gains(**g), T, 1)
    ctrl.reset(np.array([p_d[0]]), np.array([p[0]]))
    M = g["M"] if variant == "spid+aff" else 0.0
    ref = ReferenceSPID(g["K"], g["B"], g["L"], M, g["F"], T)
    ref.reset(p_d[0], p[0])
    for x, y in zip(p_d, p):
        got = (
            ctrl.step_scalar(x, y) if scalar else float(ctrl.step(np.array([x]), np.array([y]))[0])
        )
        assert got == pytest.approx(ref.step(x, y), rel=1e-12, abs=1e-12 * g["F"])


# ---------------------------------------------------------------------------------------
# The six schemes agree while unsaturated (docs/errata.md), and differ once saturated
# ---------------------------------------------------------------------------------------


def _run_any(ctrl, p_d, p, scalar):
    ctrl.reset(np.array([p_d[0]]), np.array([p[0]]))
    if scalar:
        return np.array([ctrl.step_scalar(float(x), float(y)) for x, y in zip(p_d, p)])
    return np.array([float(ctrl.step(np.array([x]), np.array([y]))[0]) for x, y in zip(p_d, p)])


@pytest.mark.parametrize("scalar", [False, True], ids=["step", "step_scalar"])
@pytest.mark.parametrize("M", [0.0, 10.0])
def test_six_schemes_agree_while_unsaturated(scalar, M):
    g = Gains(K=60000.0, B=1000.0, L=90000.0, M=M, H=0.4, J=0.04, F=1e6)
    taus = {v: _run_any(make_controller(v, g, 1e-3, 1), *_inputs_unsat(), scalar) for v in VARIANTS}
    ref = taus["psmc2+aff" if M else "psmc"]
    scale = np.max(np.abs(ref))
    assert scale > 1.0  # a meaningful signal, far from F
    assert np.max(np.abs(ref)) < 1e-3 * g.F
    groups = (
        [VARIANTS] if M == 0 else [("psmc2+aff", "psmc+aff", "spid+aff"), ("psmc2", "psmc", "spid")]
    )
    for group in groups:
        for v in group:
            np.testing.assert_allclose(
                taus[v], taus[group[0]], rtol=0, atol=1e-8 * scale, err_msg=v
            )
    if M:
        # AFF adds exactly M∇²p_d/T² (36a).
        p_d, _ = _inputs_unsat()
        acc = np.diff(np.concatenate([[p_d[0], p_d[0]], p_d]), 2) / 1e-6
        np.testing.assert_allclose(taus["psmc2+aff"] - taus["psmc2"], M * acc, atol=1e-8 * scale)
        assert np.max(np.abs(M * acc)) > 1e-3 * scale  # the groups really differ


def _inputs_unsat(n=800, amp=1e-4):
    rng = np.random.default_rng(0)
    t = np.arange(n) * 1e-3
    p_d = 0.01 + amp * (np.sin(2 * np.pi * 2 * t) + 0.3 * np.sin(2 * np.pi * 7 * t + 1.0))
    p = p_d - amp * 0.5 * np.sin(2 * np.pi * 3 * t) + rng.normal(0, amp * 0.05, n)
    p[0] = p_d[0]  # from rest with p_d(0) = p(0)
    return p_d, p


@pytest.mark.parametrize("scalar", [False, True], ids=["step", "step_scalar"])
def test_six_schemes_differ_once_saturated(scalar):
    g = Gains(K=60000.0, B=1000.0, L=90000.0, M=10.0, H=0.4, J=0.04, F=20.0)
    p_d, p = _inputs_unsat()
    p_d = p_d.copy()
    p_d[200:400] += 0.01  # 10 mm error: far outside the 20 N boundary
    taus = {v: _run_any(make_controller(v, g, 1e-3, 1), p_d, p, scalar) for v in VARIANTS}
    for v in VARIANTS:
        assert np.sum(np.abs(taus[v]) >= 20.0 * (1 - 1e-12)) > 10, v
    for i, v in enumerate(VARIANTS):
        for w in VARIANTS[i + 1 :]:
            # Before the first saturation the same-M groups coincide; afterwards all differ.
            assert np.max(np.abs(taus[v][200:] - taus[w][200:])) > 0.05 * g.F, (v, w)


def test_unsaturated_agreement_breaks_with_initial_error():
    """docs/errata.md: a start with e(0) ≠ 0 breaks the equality during the H/J transient."""
    g = Gains(K=60000.0, B=1000.0, L=90000.0, M=0.0, H=0.4, J=0.04, F=1e6)
    p_d, p = _inputs_unsat()
    p = p.copy()
    p[0] -= 1e-4
    t1 = _run_any(make_controller("psmc2", g, 1e-3, 1), p_d, p, False)
    t2 = _run_any(make_controller("spid", g, 1e-3, 1), p_d, p, False)
    assert np.max(np.abs(t1 - t2)) > 1e-3 * np.max(np.abs(t2))


# ---------------------------------------------------------------------------------------
# M = J = 0 reduces to PSMC; variants force M and J (docs/errata.md's table)
# ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("scalar", [False, True], ids=["step", "step_scalar"])
def test_m_j_zero_reduces_to_psmc(scalar):
    rng = np.random.default_rng(7)
    g = random_gains(rng)
    p_d, p = random_inputs(rng, 500, 1e-3)
    g0 = Gains(**{**g, "M": 0.0, "J": 0.0})
    t_full = _run_any(make_controller("psmc2+aff", g0, 1e-3, 1), p_d, p, scalar)
    t_psmc = _run_any(make_controller("psmc", Gains(**g), 1e-3, 1), p_d, p, scalar)
    np.testing.assert_array_equal(t_full, t_psmc)
    # And PSMC is the (24)/(25) law: check it against the reference with M = J = 0.
    t_ref, _ = run_ref(ReferencePSMC2(T=1e-3, **{**g, "M": 0.0, "J": 0.0}), p_d, p)
    np.testing.assert_allclose(t_psmc, t_ref, atol=1e-9 * g["F"])
    assert np.max(np.abs(t_psmc)) == pytest.approx(g["F"])


FORCED = {
    "psmc2+aff": (),
    "psmc2": ("M",),
    "psmc+aff": ("J",),
    "psmc": ("M", "J"),
    "spid+aff": (),
    "spid": ("M",),
}


@pytest.mark.parametrize("variant", VARIANTS)
def test_variant_forcing_table(variant):
    g = Gains(K=1.0, B=2.0, L=3.0, M=4.0, H=0.5, J=0.06, F=7.0)
    ctrl = make_controller(variant, g, 1e-3, 1)
    eff = ctrl.effective_gains
    assert ctrl.gains == g
    for name, value in g.as_dict().items():
        assert getattr(eff, name) == (0.0 if name in FORCED[variant] else value), name


@pytest.mark.parametrize("variant", ["psmc2", "psmc+aff", "psmc", "spid"])
def test_forced_variant_equals_full_variant_with_zeroed_gain(variant):
    rng = np.random.default_rng(13)
    g = random_gains(rng)
    g["J"] = min(0.2 * g["H"] ** 2, 0.05)
    p_d, p = random_inputs(rng, 400, 1e-3)
    full = "psmc2+aff" if variant.startswith("psmc") else "spid+aff"
    zeroed = Gains(**{**g, **{n: 0.0 for n in FORCED[variant]}})
    a = _run_any(make_controller(variant, Gains(**g), 1e-3, 1), p_d, p, False)
    b = _run_any(make_controller(full, zeroed, 1e-3, 1), p_d, p, False)
    c = _run_any(make_controller(full, Gains(**g), 1e-3, 1), p_d, p, False)
    np.testing.assert_array_equal(a, b)
    assert np.max(np.abs(a - c)) > 1e-3 * g["F"]


# ---------------------------------------------------------------------------------------
# Live retune: state kept, takes effect at the next step
# ---------------------------------------------------------------------------------------


def test_live_retune_matches_reference_with_kept_state():
    rng = np.random.default_rng(21)
    g1, g2 = random_gains(rng), random_gains(rng)
    g1["J"] = min(g1["J"], g1["H"] ** 2 / 4)
    g2["J"] = min(g2["J"], g2["H"] ** 2 / 4)
    p_d, p = random_inputs(rng, 600, 1e-3)
    ctrl = make_controller("psmc2+aff", Gains(**g1), 1e-3, 1)
    ctrl.reset(np.array([p_d[0]]), np.array([p[0]]))
    ref = ReferencePSMC2(T=1e-3, **g1)
    ref.reset(p_d[0], p[0])
    for k, (x, y) in enumerate(zip(p_d, p)):
        if k == 300:
            ctrl.gains = Gains(**g2)
            ref.set_gains(**g2)
        tau = float(ctrl.step(np.array([x]), np.array([y]))[0])
        tau_ref, _ = ref.step(x, y)
        F = g2["F"] if k >= 300 else g1["F"]
        assert tau == pytest.approx(tau_ref, abs=1e-9 * F), k
        assert abs(tau) <= F


@pytest.mark.parametrize("variant", VARIANTS)
def test_retune_to_same_gains_is_invisible(variant):
    rng = np.random.default_rng(2)
    g = Gains(K=60000.0, B=1000.0, L=90000.0, M=10.0, H=0.4, J=0.04, F=20.0)
    p_d, p = random_inputs(rng, 300, 1e-3)
    a = _run_any(make_controller(variant, g, 1e-3, 1), p_d, p, False)
    ctrl = make_controller(variant, g, 1e-3, 1)
    ctrl.reset(np.array([p_d[0]]), np.array([p[0]]))
    b = []
    for k, (x, y) in enumerate(zip(p_d, p)):
        if k % 50 == 25:
            ctrl.gains = g.replace()
        b.append(float(ctrl.step(np.array([x]), np.array([y]))[0]))
    np.testing.assert_array_equal(a, np.array(b))


def test_retune_takes_effect_from_next_step():
    g1 = Gains(K=60000.0, B=1000.0, L=90000.0, M=0.0, H=0.4, J=0.04, F=20.0)
    ctrl = make_controller("psmc2", g1, 1e-3, 1)
    ctrl.reset(np.ones(1), np.zeros(1))  # constant 1 m error: τ* = Cs·1 ≈ 26 N > F
    assert float(ctrl.step(np.ones(1), np.zeros(1))[0]) == 20.0
    ctrl.gains = g1.replace(F=5.0)
    assert ctrl.gains.F == 5.0
    assert float(ctrl.step(np.ones(1), np.zeros(1))[0]) == 5.0
    ctrl.reset(np.ones(1), np.zeros(1))
    ctrl.gains = g1.replace(F=3.0)
    assert ctrl.step_scalar(1.0, 0.0) == 3.0
    ctrl.gains = g1.replace(F=50.0)  # now unsaturated: τ = τ* = Cs σ + ...
    ctrl.reset(np.ones(1), np.zeros(1))
    Cs = psmc2_coefficients(60000.0, 1000.0, 90000.0, 0.4, 0.04, 1e-3)[0]
    assert ctrl.step_scalar(1.0, 0.0) == pytest.approx(Cs, rel=1e-12)
    assert 20.0 < Cs < 50.0


def test_gain_warning_still_runs():
    with pytest.warns(GainWarning):
        g = Gains(H=0.1, J=0.01)  # J > H²/4 = 0.0025
    ctrl = make_controller("psmc2+aff", g, 1e-3, 1)
    p_d, p = _inputs_unsat()
    tau = _run_any(ctrl, p_d, p, False)
    assert np.all(np.isfinite(tau)) and np.max(np.abs(tau)) <= 20.0
    assert np.max(np.abs(tau)) > 0.1


# ---------------------------------------------------------------------------------------
# Live retune under hypothesis: any sequence of gain changes, incl. zeros for M, H, J
# ---------------------------------------------------------------------------------------

_gain_sets = st.fixed_dictionaries(
    {
        "K": st.floats(1e2, 1e6),
        "B": st.floats(1.0, 1e4),
        "L": st.one_of(st.just(0.0), st.floats(1.0, 1e6)),
        "M": st.one_of(st.just(0.0), st.floats(0.01, 20.0)),
        "H": st.one_of(st.just(0.0), st.floats(0.01, 1.0)),
        "J": st.one_of(st.just(0.0), st.floats(1e-4, 0.1)),
        "F": st.floats(0.5, 100.0),
    }
)


@settings(max_examples=60, deadline=None)
@given(
    variant=st.sampled_from(VARIANTS),
    schedule=st.lists(st.tuples(st.integers(1, 40), _gain_sets), min_size=1, max_size=4),
    seed=st.integers(0, 2**16),
)
def test_live_retune_keeps_state_and_bounds(variant, schedule, seed):
    """Retune at arbitrary steps: τ equals the reference that keeps its state and switches
    gains at the same step; never NaN; |τ| ≤ the F in force."""
    rng = np.random.default_rng(seed)
    n = sum(k for k, _ in schedule) + 20
    p_d, p = random_inputs(rng, n, 1e-3)
    g0 = schedule[0][1]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", GainWarning)
        ctrl = make_controller(variant, Gains(**g0), 1e-3, 1)
    ctrl.reset(np.array([p_d[0]]), np.array([p[0]]))
    forced = {n: 0.0 for n in FORCED[variant]}
    if variant.startswith("psmc"):
        ref = ReferencePSMC2(T=1e-3, **{**g0, **forced})
    else:
        ref = ReferenceSPID(g0["K"], g0["B"], g0["L"], 0.0 if forced else g0["M"], g0["F"], 1e-3)
    ref.reset(p_d[0], p[0])
    changes, k_change = {}, 0
    for k_after, g in schedule[1:]:
        k_change += k_after
        changes[k_change] = g
    F, a_hist = g0["F"], []
    for k in range(n):
        if k in changes:
            g = changes[k]
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", GainWarning)
                ctrl.gains = Gains(**g)
            F = g["F"]
            if variant.startswith("psmc"):
                ref.set_gains(**{**g, **forced})
            else:
                ref.K, ref.B, ref.L, ref.F = g["K"], g["B"], g["L"], g["F"]
                ref.M = 0.0 if forced else g["M"]
        tau = float(ctrl.step(np.array([p_d[k]]), np.array([p[k]]))[0])
        assert math.isfinite(tau) and abs(tau) <= F
        if variant.startswith("psmc"):
            tau_ref, _ = ref.step(p_d[k], p[k])
            a_hist.append(float(ctrl.proxy_state()[0]))
            ref.a = [a_hist[k - i] if k >= i else 0.0 for i in range(3)]  # per-step check
            tol = 1e-9 * F + 1e-13 * ref.term_scale  # small F after a large p_d jump
        else:
            tau_ref = ref.step(p_d[k], p[k])
            tol = 1e-9 * F
        assert tau == pytest.approx(tau_ref, abs=tol), k


def test_retune_jump_is_the_pid_change_on_the_kept_proxy():
    """Documented meaning of carrying the proxy across a gain change (PSMC2 docstring).

    Unsaturated, with H and J unchanged, (26b) fixes a(k) whatever K, B, L are, so at the
    change τ jumps by exactly ΔB∇²a/T² + ΔK∇a/T + ΔL·a (26a) on the kept proxy history.
    """
    T, k0 = 1e-3, 300
    g1 = Gains(K=60000.0, B=1000.0, L=90000.0, M=10.0, H=0.4, J=0.04, F=1e6)
    g2 = g1.replace(K=30000.0, B=1500.0, L=20000.0)
    p_d, p = _inputs_unsat()
    same = make_controller("psmc2+aff", g1, T, 1)
    tuned = make_controller("psmc2+aff", g1, T, 1)
    for c in (same, tuned):
        c.reset(np.array([p_d[0]]), np.array([p[0]]))
    a_hist = [0.0, 0.0, 0.0]
    for k in range(k0 + 1):
        if k == k0:
            tuned.gains = g2
        t_same = float(same.step(np.array([p_d[k]]), np.array([p[k]]))[0])
        t_tuned = float(tuned.step(np.array([p_d[k]]), np.array([p[k]]))[0])
        a_hist.append(float(same.proxy_state()[0]))
        if k < k0:
            assert t_tuned == t_same
    a, a1, a2 = a_hist[-1], a_hist[-2], a_hist[-3]
    assert float(tuned.proxy_state()[0]) == pytest.approx(a, rel=1e-9)
    jump = (
        (g2.B - g1.B) * (a - 2 * a1 + a2) / T**2 + (g2.K - g1.K) * (a - a1) / T + (g2.L - g1.L) * a
    )
    assert abs(jump) > 0.01 * abs(t_same)  # the change is visible
    assert t_tuned - t_same == pytest.approx(jump, rel=1e-6, abs=1e-9 * abs(t_same))
