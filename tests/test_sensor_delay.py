"""plants/sensor.py's delay: the reading at k is the value formed at k - d; the batched
loop (app/run/batch1dof.py) runs it bit for bit as run_1dof does; a delay makes the
contact loop less stable."""

from __future__ import annotations

import numpy as np
import pytest
from run_util import exp1_lanes

from app.experiments.common import (
    run_1dof,
)
from app.map.cells import contact_metrics
from app.run import batch1dof
from plants.sensor import ForceSensor, SensorError, SensorParams


@pytest.mark.parametrize("d", [1, 3, 7])
def test_reading_is_the_undelayed_reading_d_samples_before(d):
    forces = np.sin(np.arange(40) * 0.37) * 5.0
    for extra in ({}, {"cutoff_hz": 50.0}, {"noise_std": 0.3, "seed": 4},
                  {"noise_std": 0.3, "seed": 4, "cutoff_hz": 80.0, "order": 2}):
        ref, dl = ForceSensor(SensorParams(**extra)), ForceSensor(SensorParams(delay=d, **extra))
        r0 = ref.reset(2.0)
        assert dl.reset(2.0) == 2.0  # the steady state of the reset, before any noise
        undelayed = [r0] + [ref.measure_scalar(float(f)) for f in forces]
        delayed = [2.0] + [dl.measure_scalar(float(f)) for f in forces]
        assert delayed[:d] == [2.0] * d
        assert delayed[d:] == undelayed[:len(undelayed) - d]


def test_arrays_are_delayed_alike_and_a_delay_is_not_ideal():
    s = ForceSensor(SensorParams(delay=2))
    assert not s.is_ideal and ForceSensor(SensorParams()).is_ideal
    s.reset(np.zeros(3))
    out = [s.measure(np.full(3, float(k))) for k in range(1, 5)]
    np.testing.assert_array_equal(np.array(out)[:, 0], [0.0, 0.0, 1.0, 2.0])


@pytest.mark.parametrize("bad", [-1, 1.5, True, "2", 100000])
def test_bad_delay_is_refused_in_one_line(bad):
    with pytest.raises(SensorError, match="delay"):
        SensorParams(delay=bad)
    assert SensorParams(delay=3.0).delay == 3


def _lanes(env_kind, sensor, variants=("psmc2+aff", "spid+aff", "psmc+aff")):
    return exp1_lanes(env_kind, sensor=sensor, variants=variants)


@pytest.mark.parametrize("parallel", [True, False], ids=["prange", "serial"])
@pytest.mark.parametrize("sensor", [SensorParams(delay=4),
                                    SensorParams(delay=2, noise_std=0.05, cutoff_hz=100.0,
                                                 order=2, seed=3)], ids=["pure", "noisy"])
def test_batched_delay_equals_run_1dof_to_the_bit(sensor, parallel):
    for env_kind in ("pole", "rubber"):
        ref = run_1dof(_lanes(env_kind, sensor), 0.8, on_diverge="stop")
        got = batch1dof.run_lanes(_lanes(env_kind, sensor), 0.8, parallel=parallel)
        for a, b in zip(ref, got):
            for s in ("p", "p_d", "tau", "f", "sigma"):
                np.testing.assert_array_equal(getattr(a, s), getattr(b, s), err_msg=s)
            assert a.extra.get("diverged_at") == b.extra.get("diverged_at")


def test_a_batch_mixes_delays_and_no_delay():
    def build():
        return [lane for d in (0, 1, 5) for lane in _lanes("pole", SensorParams(delay=d),
                                                           ("psmc2+aff",))]
    ref = [run_1dof([lane], 0.6, on_diverge="stop")[0] for lane in build()]
    got = batch1dof.run_lanes(build(), 0.6)
    for a, b in zip(ref, got):
        np.testing.assert_array_equal(a.f, b.f)
    assert not np.array_equal(got[0].f, got[2].f)  # the delay changed the run


def test_a_delay_makes_the_contact_loop_less_stable():
    """On the stiff pole the admittance (40) closes a loop through the contact force:
    delaying f by d samples takes phase out of it, so the force error after the f_d steps
    grows with d and, far enough, the robot bounces off the pole."""
    rms, lost = [], []
    for d in (0, 2, 5):
        (tr,) = run_1dof(_lanes("pole", SensorParams(delay=d), ("psmc2+aff",)), 3.0,
                         on_diverge="stop")
        keep = tr.t >= 0.5
        rms.append(float(np.sqrt(np.mean((tr.f[keep, 0] - tr.f_d[keep, 0]) ** 2))))
        lost.append(contact_metrics(tr.t, tr.f[:, 0], tr.f_d[:, 0])[0])
    assert rms[0] < rms[1] < rms[2]
    assert lost[0] == 0.0 and lost[2] > 0.1
