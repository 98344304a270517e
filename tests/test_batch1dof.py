"""app/run/batch1dof.py: N lanes in one compiled loop, each lane equal to run_1dof's trace.

Every lane of a batch is compared with the same lane run alone through
:func:`app.experiments.common.run_1dof` (fused and per-call paths agree bit for bit,
tests/test_fast1dof.py), for every variant, both environments, free space, a hand, noisy
filtered sensors, substeps, per-lane parameters and divergence.
"""

from __future__ import annotations

import numpy as np
import pytest
from run_util import assert_same_traces, exp1_lanes

from app.bench import batch as bench_batch
from app.bench import runner
from app.experiments.common import (
    PAPER_GAINS,
    ConstantSchedule,
    contact_position,
    make_environment,
    make_lane,
    run_1dof,
)
from app.run import batch1dof
from controllers import VARIANTS, Gains
from plants.contact import NoContact, Wall
from plants.hand import BackAndForth
from plants.joint1dof import Joint1DOFParams
from plants.sensor import SensorParams


def _same(ref, got):
    """The batch and run_1dof agree to the bit, and on when each lane diverged."""
    assert_same_traces(ref, got, diverged_at=True)


@pytest.mark.parametrize("parallel", [True, False], ids=["prange", "serial"])
@pytest.mark.parametrize("hand", [False, True], ids=["no-hand", "hand"])
@pytest.mark.parametrize("env_kind", ["pole", "rubber", "free"])
def test_every_variant_equals_run_1dof(env_kind, hand, parallel):
    env = make_environment(env_kind)
    motion = BackAndForth(center=contact_position(env, 1.0), fade_in=0.1) if hand else None
    ref = run_1dof(exp1_lanes(env_kind, hand), 1.2, hand_motion=motion, on_diverge="stop")
    got = batch1dof.run_lanes(exp1_lanes(env_kind, hand), 1.2, hand_motion=motion,
                              parallel=parallel)
    _same(ref, got)
    if env_kind != "free":  # the runs did something: contact, switching f_d, saturation
        assert all(np.min(tr.f) < -0.5 for tr in got)
        assert any(np.any(tr.saturated) for tr in got)
        assert len(np.unique(got[0].f_d)) == 2
    if hand:  # the hand moved the robot
        assert np.ptp(got[0].p) > 5e-3


def test_one_batch_mixes_environments_variants_gains_and_hands():
    """Each lane has its own parameters: a mixed batch equals each lane run alone."""
    rng = np.random.default_rng(7)

    def build():
        lanes, motions = [], []
        for i in range(12):
            env_kind = ("pole", "rubber", "free")[i % 3]
            g = PAPER_GAINS.replace(K=float(rng.uniform(2e4, 2e5)), L=float(rng.uniform(1e4, 3e5)),
                                    F=float(rng.uniform(10, 40)))
            (lane,) = exp1_lanes(env_kind, hand=i % 2 == 1, variants=(VARIANTS[i % 6],), gains=g,
                             plant_params=Joint1DOFParams(mass=float(rng.uniform(6, 14))))
            lanes.append(lane)
            p0 = lane.plant.position_scalar()
            motions.append(BackAndForth(amplitude=0.02, center=p0, fade_in=0.2)
                           if i % 2 else None)
        return lanes, motions

    state = rng.bit_generator.state
    lanes, motions = build()
    got = batch1dof.run_lanes(lanes, 0.8, hand_motion=motions)
    rng.bit_generator.state = state
    ref_lanes, ref_motions = build()
    ref = [run_1dof([lane], 0.8, hand_motion=m, on_diverge="stop")[0]
           for lane, m in zip(ref_lanes, ref_motions)]
    _same(ref, got)
    assert len({float(tr.tau.max()) for tr in got}) > 6  # the lanes really differ


@pytest.mark.parametrize("order", [1, 2])
def test_noisy_filtered_sensor_draws_the_same_noise(order):
    sensor = SensorParams(noise_std=0.05, cutoff_hz=100.0, order=order, seed=3)
    ref = run_1dof(exp1_lanes("rubber", True, sensor=sensor), 0.6, on_diverge="stop")
    got = batch1dof.run_lanes(exp1_lanes("rubber", True, sensor=sensor), 0.6)
    _same(ref, got)
    assert np.std(np.diff(got[0].f[:, 0])) > 1e-3  # the noise is there
    # a filter alone (no noise) and noise alone (no filter)
    for sp in (SensorParams(cutoff_hz=30.0, order=order), SensorParams(noise_std=0.2, seed=1)):
        _same(run_1dof(exp1_lanes("pole", sensor=sp), 0.6, on_diverge="stop"),
              batch1dof.run_lanes(exp1_lanes("pole", sensor=sp), 0.6))


def test_substeps_are_run_as_the_plant_runs_them():
    params = Joint1DOFParams(mass=1.0)  # the stiff pole against 1 kg needs substeps
    lanes = exp1_lanes("pole", True, plant_params=params)
    assert lanes[0].plant.substeps > 1
    motion = BackAndForth(amplitude=0.01, center=lanes[0].plant.position_scalar(), fade_in=0.1)
    ref = run_1dof(exp1_lanes("pole", True, plant_params=params), 0.6, hand_motion=motion,
                   on_diverge="stop")
    _same(ref, batch1dof.run_lanes(lanes, 0.6, hand_motion=motion))
    fixed = Joint1DOFParams(substeps=4)
    _same(run_1dof(exp1_lanes("rubber", plant_params=fixed), 0.6, on_diverge="stop"),
          batch1dof.run_lanes(exp1_lanes("rubber", plant_params=fixed), 0.6))


def test_constant_hand_target_and_hand_without_target():
    a, b = (exp1_lanes("free", True, ("psmc+aff", "spid")) for _ in range(2))
    for lane in a + b:
        lane.plant.hand_target = 0.05
    got = batch1dof.run_lanes(a, 0.5)
    _same(run_1dof(b, 0.5, on_diverge="stop"), got)
    assert got[0].p[-1, 0] > 0.01  # pulled toward the target
    # a hand object with no target is off
    _same(run_1dof(exp1_lanes("pole", True), 0.3, on_diverge="stop"),
          batch1dof.run_lanes(exp1_lanes("pole", True), 0.3))


def test_a_diverged_lane_stops_at_the_same_chunk_and_the_others_go_on():
    def build():
        bad = make_lane("psmc", PAPER_GAINS, NoContact(), (1.0, 1.0), 0.0, ConstantSchedule(5.0),
                        plant_params=Joint1DOFParams(coulomb=0.0, speed_limit=0.2))
        return [bad] + exp1_lanes("pole", variants=("psmc2+aff",))

    lanes = build()
    got = batch1dof.run_lanes(lanes, 2.0)
    ref = [run_1dof([lane], 2.0, on_diverge="stop")[0] for lane in build()]
    _same(ref, got)
    assert lanes[0].diverged and not lanes[1].diverged
    assert 0.0 < got[0].extra["diverged_at"] < 2.0 and np.isnan(got[0].f[-1, 0])
    assert np.all(np.isfinite(got[1].f))


def test_run_batch_records_only_what_is_asked_and_refuses_unknown_signals():
    lanes = exp1_lanes("pole", variants=("psmc2+aff", "spid+aff"))
    batch = batch1dof.pack(lanes, 0.3)
    sig, end = batch1dof.run_batch(batch, ("f", "tau"), parallel=False)
    assert set(sig) == {"f", "tau"} and sig["f"].shape == (2, 300)
    assert end.tolist() == [300, 300]
    ref = run_1dof(exp1_lanes("pole", variants=("psmc2+aff", "spid+aff")), 0.3)
    np.testing.assert_array_equal(sig["f"], np.stack([tr.f[:, 0] for tr in ref]))
    with pytest.raises(ValueError, match="cannot record.*'x'"):
        batch1dof.run_batch(batch, ("x",))
    # a shared f_d given as samples
    batch = batch1dof.pack(exp1_lanes("pole", variants=("psmc2",)), 0.3, f_d=[-4.0] * 300)
    sig, _ = batch1dof.run_batch(batch, ("f",))
    ref = run_1dof([make_lane("psmc2", PAPER_GAINS, Wall(), (5.0, 5.0), contact_position(Wall(), 1),
                              ConstantSchedule(-4.0))], 0.3)
    np.testing.assert_array_equal(sig["f"][0], ref[0].f[:, 0])
    with pytest.raises(ValueError, match="f_d has 10 samples"):
        batch1dof.pack(exp1_lanes("pole", variants=("psmc2",)), 0.3, f_d=[-4.0] * 10)


def test_lanes_the_kernel_does_not_cover_are_refused_with_the_reason():
    (elastic,) = exp1_lanes("pole", variants=("psmc2",), plant_params=Joint1DOFParams(elastic=True))
    assert "elastic" in batch1dof.batch_reason(elastic)
    gains = Gains(**{k: np.array([v]) for k, v in PAPER_GAINS.as_dict().items()})
    (arrays,) = exp1_lanes("pole", variants=("psmc2",), gains=gains)
    assert "not scalar" in batch1dof.batch_reason(arrays)
    (limited,) = exp1_lanes("pole", variants=("psmc2",))
    limited.admittance.set_limits(-0.01, 0.01)
    assert "limits" in batch1dof.batch_reason(limited)
    (ok,) = exp1_lanes("rubber", variants=("spid",))
    assert batch1dof.batch_reason(ok) is None
    with pytest.raises(ValueError, match="cannot run batched: elastic"):
        batch1dof.run_lanes([ok, elastic], 0.1)


def test_warm_up_returns_the_time_it_took():
    assert batch1dof.warm_up() >= 0.0


def test_bench_section_reports_lane_steps_per_second_with_its_target():
    ctx = runner.BenchContext(quick=True, repeats=1, scale=0.05)
    rows = bench_batch.many_lanes_section(ctx)
    assert [r.name.split(", ")[1] for r in rows] == ["Exp I on the pole", "Exp I on the rubber"]
    for r in rows:
        assert r.unit == "lane-steps/s" and r.value > 0
        assert (r.status == "PASS") == (r.value >= bench_batch.MIN_LANE_STEPS)
        assert "0 diverged" in r.note
    assert bench_batch.many_lanes_section in runner.SECTIONS
    assert "app.bench.batch" in runner.EXTENSION_MODULES
