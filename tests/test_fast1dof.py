"""app/run/fast1dof.py: the fused 1-DOF loop gives the per-call path's traces and final state
bit for bit, and run_1dof falls back to the per-call path where the kernel does not apply."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from run_util import assert_same_traces, exp1_lanes

import app.experiments.common as common
from app.bench import core as bench
from app.experiments.common import (
    PAPER_GAINS,
    ConstantSchedule,
    SquareSchedule,
    contact_position,
    make_environment,
    make_lane,
    run_1dof,
)
from app.run import fast1dof
from app.run.loop import DivergedError, run
from controllers import PSMC2AFF, VARIANTS, Gains
from plants.contact import NoContact, Wall
from plants.hand import BackAndForth, SpringHand1D
from plants.joint1dof import Joint1DOFParams
from plants.sensor import SensorParams


@pytest.fixture
def spy(monkeypatch):
    """Count run_1dof's calls of the kernel."""
    calls = []
    real = common.run_fused

    def counted(*args, **kwargs):
        calls.append(args[0])
        return real(*args, **kwargs)

    monkeypatch.setattr(common, "run_fused", counted)
    return calls


def _state(lane):
    """Everything the per-call path leaves behind in the lane's objects."""
    s, a, pl = lane.servo, lane.admittance, lane.plant
    arrays = [np.asarray(getattr(s, n)).tolist() for n in ("a1", "a2", "a3", "integral",
                                                           "pd1", "pd2", "e1", "e2")
              if hasattr(s, n)]
    sensor = pl.sensor
    return (
        list(s._s), s.sigma_scalar, list(a._s), a.p_d.tolist(), a.v_d.tolist(), arrays,
        pl._p, pl._v, pl.f_env, pl.f_hand, pl.f_measured, pl.hand_target,
        sensor._y, sensor._z1, sensor._z2, sensor.reading, sensor._rng.getstate(),
    )


@pytest.mark.parametrize("hand", [False, True], ids=["no-hand", "hand"])
@pytest.mark.parametrize("env_kind", ["pole", "rubber", "free"])
def test_fused_equals_per_call_and_loop_run_for_every_variant(env_kind, hand, spy):
    env = make_environment(env_kind)
    motion = BackAndForth(center=contact_position(env, 1.0), fade_in=0.1) if hand else None
    duration = 0.6  # Exp I's schedule switches at 0.5 s
    fused_lanes, call_lanes, ref_lanes = (exp1_lanes(env_kind, hand) for _ in range(3))
    for lane in fused_lanes:
        assert fast1dof.fused_reason(lane.servo, lane.admittance, lane.plant) is not None
        lane.reset()  # the admittance's scalar state exists after a reset
        assert fast1dof.fused_reason(lane.servo, lane.admittance, lane.plant) is None
    fused = run_1dof(fused_lanes, duration, hand_motion=motion, record_extra=True)
    assert len(spy) == len(VARIANTS)
    calls = run_1dof(call_lanes, duration, hand_motion=motion, record_extra=True, fused=False)
    assert len(spy) == len(VARIANTS)  # fused=False never calls the kernel

    def before_step(t, k):
        for lane in ref_lanes:
            lane.plant.hand_target = motion.target(t)

    ref = run(ref_lanes, duration, 1e-3, before_step=before_step if hand else None)
    assert_same_traces(fused, calls, extra=("p_link", "f_env", "f_hand"))
    assert_same_traces(fused, ref)
    for a, b in zip(fused_lanes, call_lanes):
        assert _state(a) == _state(b), a.name
    # The runs did something: contact and saturation, or motion in free space.
    if env_kind != "free":
        assert all(np.min(tr.f) < -0.5 for tr in fused)
        assert any(np.any(tr.saturated) for tr in fused)
    else:
        assert all(abs(tr.p[-1, 0] - tr.p[0, 0]) > 1e-3 for tr in fused)
    if hand:
        assert all(np.max(np.abs(tr.extra["f_hand"])) > 1.0 for tr in fused)
    else:
        assert all(np.all(tr.extra["f_hand"] == 0.0) for tr in fused)


def test_noisy_filtered_sensor_runs_fused_with_the_same_noise_stream(spy):
    for order in (1, 2):
        sensor = SensorParams(noise_std=0.05, cutoff_hz=100.0, order=order, seed=3)
        a, b = (exp1_lanes("rubber", False, ("psmc2+aff", "spid"), sensor=sensor) for _ in range(2))
        fused, calls = run_1dof(a, 0.6), run_1dof(b, 0.6, fused=False)
        assert_same_traces(fused, calls)
        assert [_state(x) for x in a] == [_state(y) for y in b]
        assert np.std(np.diff(fused[0].f[:, 0])) > 1e-3  # the noise is there
    assert len(spy) == 4


def test_hand_object_without_target_and_a_constant_target(spy):
    # Hand attached but never given a target: off, f_hand = 0 (the plant writes 0.0).
    a, b = (exp1_lanes("pole", True, ("psmc2+aff",)) for _ in range(2))
    assert_same_traces(run_1dof(a, 0.3, record_extra=True),
                       run_1dof(b, 0.3, record_extra=True, fused=False), extra=("f_hand", "f_env"))
    assert _state(a[0]) == _state(b[0]) and a[0].plant.hand_target is None
    # A target set once by the caller, no hand_motion: the hand pulls with a fixed target.
    a, b = (exp1_lanes("free", True, ("psmc+aff", "spid+aff")) for _ in range(2))
    for lane in a + b:
        lane.plant.hand_target = 0.05
    fa = run_1dof(a, 0.5, record_extra=True)
    assert_same_traces(fa, run_1dof(b, 0.5, record_extra=True, fused=False),
                       extra=("f_hand", "p_link"))
    assert fa[0].p[-1, 0] > 0.01  # pulled toward the target
    assert [_state(x) for x in a] == [_state(y) for y in b]
    assert len(spy) == 3


def test_a_run_can_be_continued_by_either_path_after_a_retune(spy):
    def fresh():
        return exp1_lanes("pole", False, ("psmc2+aff", "spid+aff"))

    def retune(lanes):
        for lane in lanes:
            lane.servo.gains = PAPER_GAINS.replace(K=3e4, H=0.45)
            lane.admittance.set_params(3.0, 8.0)

    paths = [(True, True), (True, False), (False, True), (False, False)]
    results = []
    for first, second in paths:
        lanes = fresh()
        t1 = run_1dof(lanes, 0.4, fused=first)
        retune(lanes)
        t2 = run_1dof(lanes, 0.4, fused=second, reset=False)
        results.append((t1, t2, [_state(x) for x in lanes]))
    for t1, t2, st in results[1:]:
        assert_same_traces(t1, results[0][0])
        assert_same_traces(t2, results[0][1])
        assert st == results[0][2]
    # the continued run starts where the first ended (no reset): p_d carries over
    assert results[0][1][0].p_d[0, 0] != results[0][0][0].p_d[0, 0]
    assert not np.array_equal(results[0][1][0].tau, results[0][0][0].tau)
    assert len(spy) == 8


def test_diverged_lane_stops_or_raises_as_on_the_per_call_path(spy):
    def lane():
        return make_lane("psmc", PAPER_GAINS, NoContact(), (1.0, 1.0), 0.0, ConstantSchedule(5.0),
                         plant_params=Joint1DOFParams(coulomb=0.0, speed_limit=0.05))

    a, b = lane(), lane()
    fa, fb = run_1dof([a], 2.0, on_diverge="stop")[0], run_1dof([b], 2.0, on_diverge="stop",
                                                                 fused=False)[0]
    assert a.diverged and b.diverged
    assert_same_traces([fa], [fb])
    assert fa.extra["diverged_at"] == fb.extra["diverged_at"] < 2.0
    assert np.isnan(fa.p[-1, 0])
    assert _state(a) == _state(b)
    messages = []
    for fused in (True, False):
        with pytest.raises(DivergedError) as exc:
            run_1dof([lane()], 2.0, fused=fused)
        messages.append(str(exc.value))
    assert messages[0] == messages[1] and "diverged by t =" in messages[0]
    assert len(spy) == 2


class _SoftWall(Wall):
    """A Wall subclass: the plant calls its force(); the kernel does not inline it."""


class _Offset(PSMC2AFF):
    def step_scalar(self, p_d, p):
        return super().step_scalar(p_d, p) + 0.5


@pytest.mark.parametrize(
    "case, reason",
    [
        ("elastic", "elastic"),
        ("substeps", "substeps"),
        ("env subclass", "_SoftWall"),
        ("servo subclass", "overrides step_scalar"),
    ],
)
def test_unsupported_lanes_fall_back_to_the_per_call_path(case, reason, spy):
    def build():
        kw = {}
        env = Wall()
        if case == "elastic":
            kw["plant_params"] = Joint1DOFParams(elastic=True)
        elif case == "substeps":
            kw["plant_params"] = Joint1DOFParams(substeps=3)
        elif case == "env subclass":
            env = _SoftWall()
        lane = make_lane("psmc2+aff", PAPER_GAINS, env, (5.0, 5.0), contact_position(Wall(), 1.0),
                         SquareSchedule(), hand=SpringHand1D(), **kw)
        if case == "servo subclass":
            lane.servo = _Offset(PAPER_GAINS, 1e-3, 1)
        return lane

    lane = build()
    lane.reset()
    why = fast1dof.fused_reason(lane.servo, lane.admittance, lane.plant)
    assert why is not None and reason in why
    motion = BackAndForth(center=-5e-6, fade_in=0.1)
    fast = run_1dof([build()], 0.6, hand_motion=motion, record_extra=True)
    assert spy == []  # the kernel was not used
    calls = run_1dof([build()], 0.6, hand_motion=motion, record_extra=True, fused=False)
    assert_same_traces(fast, calls, extra=("p_link", "f_env", "f_hand"))
    assert np.min(fast[0].f) < -0.5
    if case == "servo subclass":  # its own step_scalar ran: τ reaches F + 0.5
        assert np.max(np.abs(fast[0].tau)) == PAPER_GAINS.F + 0.5
    else:  # and it is app.run.loop.run (which steps the servo's array path)
        ref_lane = build()

        def before_step(t, k):
            ref_lane.plant.hand_target = motion.target(t)

        assert_same_traces(fast, run([ref_lane], 0.6, 1e-3, before_step=before_step))


def test_non_scalar_gains_are_not_fused():
    gains = Gains(**{k: np.array([v]) for k, v in PAPER_GAINS.as_dict().items()})
    lane = make_lane("psmc2+aff", gains, Wall(), (5.0, 5.0), 0.0, ConstantSchedule(-5.0))
    lane.reset()
    why = fast1dof.fused_reason(lane.servo, lane.admittance, lane.plant)
    assert why is not None and "not scalar" in why
    assert lane.servo._scalar is None  # so the kernel has no coefficients to read


def test_run_fused_direct_call_fills_buffers_and_leaves_the_objects_as_step_scalar_does():
    def build():
        lane = exp1_lanes("rubber", True, ("psmc2",))[0]
        lane.reset()
        return lane

    a, b = build(), build()
    n = 700
    targets = [-0.138 + 0.01 * math.sin(0.01 * k) for k in range(n)]
    f_ds = [-3.0 if k < 350 else -6.0 for k in range(n)]
    out = tuple([math.nan] * n for _ in range(5))
    extra = tuple([math.nan] * n for _ in range(3))
    assert fast1dof.run_fused(a.servo, a.admittance, a.plant, f_ds, targets, out, extra,
                              check_every=7) == n
    pl, adm, servo = b.plant, b.admittance, b.servo
    for k in range(n):
        pl.hand_target = targets[k]
        p, f = pl.position_scalar(), pl.measured_force_scalar()
        assert (extra[0][k], extra[1][k], extra[2][k]) == (pl.link_position, pl.f_env, pl.f_hand)
        p_d = adm.step_scalar(f, f_ds[k])
        tau = servo.step_scalar(p_d, p)
        pl.step_scalar(tau)
        assert (out[0][k], out[1][k], out[2][k], out[3][k], out[4][k]) == (
            p, p_d, tau, f, servo.sigma_scalar), k
    assert _state(a) == _state(b)
    assert fast1dof.run_fused(a.servo, a.admittance, a.plant, []) == 0  # zero samples: no-op
    assert _state(a) == _state(b)


def test_bench_kernel_rows_measure_the_same_trace():
    assert bench._fused_mismatch("psmc2+aff", "pole", "ideal", n=300) == 0.0
    assert bench._fused_mismatch("spid+aff", "rubber", "noisy", n=300) == 0.0
    loop, plant = bench._fused_loop("psmc2+aff", "pole", "ideal")
    p0 = plant.position_scalar()
    loop(200)
    assert plant.position_scalar() != p0 and plant.is_finite()
    assert plant.f_measured < 0.0  # pressing on the pole


def test_kernel_reads_its_parameters_from_the_objects():
    lane = exp1_lanes("pole", False, ("psmc+aff",))[0]
    lane.reset()
    before = lane.servo._scalar
    lane.servo.gains = dataclasses.replace(PAPER_GAINS, F=5.0)
    assert lane.servo._scalar != before
    tr = run_1dof([lane], 0.2, reset=False)[0]
    assert np.max(np.abs(tr.tau)) == 5.0  # the new F, through servo._scalar
