"""Metrics on hand-made arrays, the fast 1-DOF loop against app.run.loop.run, the experiments'
command line, and the paper's closed-loop claims of Sec. V-B..V-D with numeric margins.

Claims that do not reproduce with the plant's documented defaults are kept as strict
expected failures with the measured figures in the reason (the defaults were chosen
once, from the hardware, before any claim was checked; see plants/joint1dof.py).
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from run_util import assert_same_traces, exp1_lanes

from app import metrics
from app.experiments import exp1, exp2, exp3
from app.experiments.common import (
    PAPER_GAINS,
    ConstantSchedule,
    make_lane,
    run_1dof,
)
from app.run.loop import Trace, run
from controllers import LABELS
from plants.contact import NoContact
from plants.hand import BackAndForth, SpringHand1D
from plants.joint1dof import Joint1DOFParams
from plants.sensor import SensorParams


# -- metrics on tiny arrays -----------------------------------------------------------------
def test_rms_force_error_after_the_first_switch():
    t = np.array([0.0, 0.1, 0.2, 0.3])
    f = np.array([0.0, -1.0, -3.0, -5.0])
    fd = np.array([-8.0, -8.0, -3.0, -3.0])
    assert metrics.rms_force_error(t, f, fd, 0.2) == pytest.approx(math.sqrt((0 + 4) / 2))
    assert metrics.rms([3.0, 4.0]) == pytest.approx(math.sqrt(12.5))


def test_contact_lost_fraction_counts_only_when_contact_is_wanted():
    f = np.array([-1.0, 0.0, 0.5, -2.0, 0.0])
    fd = np.array([-3.0, -3.0, -3.0, -3.0, 0.0])  # last sample: no contact wanted
    assert metrics.contact_lost_fraction(f, fd) == pytest.approx(2 / 4)
    assert math.isnan(metrics.contact_lost_fraction(f, np.zeros(5)))


def test_saturation_fraction_and_reversals():
    tau = np.array([20, 20, -20, 5, -20, 20, 0, 0, 0, -20], float)
    sat = np.abs(tau) >= 20
    assert metrics.saturation_fraction(sat) == pytest.approx(6 / 10)
    # +F->-F (k=1->2), -F->+F (4->5), +F ... -F across a 3-sample gap (5->9).
    assert metrics.saturation_reversals(tau, sat, max_gap=50) == 3
    assert metrics.saturation_reversals(tau, sat, max_gap=2) == 2
    assert metrics.saturation_reversals(np.array([20.0, 20.0]), np.array([True, True])) == 0


def test_reaching_to_sliding_jumps():
    tau = np.array([20.0, 20.0, 12.0, 19.0, 20.0, 19.5, -20.0, -3.0])
    sat = np.abs(tau) >= 20
    np.testing.assert_allclose(metrics.reaching_to_sliding_jumps(tau, sat), [8.0, 0.5, 17.0])
    assert metrics.max_transition_jump(tau, sat) == pytest.approx(17.0)
    assert metrics.max_transition_jump(np.ones(4), np.zeros(4, bool)) == 0.0


def test_peak_roughness_bounces():
    f = np.array([0.0, -2.0, -4.0, 0.0, -1.0, 3.0])
    assert metrics.peak_abs(f) == 4.0
    assert metrics.roughness(f, 0.5) == pytest.approx(math.sqrt(np.mean((np.diff(f) / 0.5) ** 2)))
    assert metrics.bounce_count(f) == 2
    assert metrics.first_contact_index(f) == 1
    assert metrics.first_contact_index(np.zeros(3)) is None


def test_force_metrics_of_a_trace():
    n = 4
    col = lambda x: np.asarray(x, float).reshape(n, 1)  # noqa: E731
    tr = Trace(
        "x",
        np.arange(n) * 1e-3,
        col([0] * 4),
        col([0] * 4),
        col([20, 20, 3, 3]),
        col([-1, 0, -3, -3]),
        col([-3] * 4),
        col([0] * 4),
        col([1, 1, 0, 0]).astype(bool),
    )
    m = metrics.force_metrics(tr)
    assert m["lost"] == pytest.approx(0.25)
    assert m["max_jump"] == pytest.approx(17.0)
    assert m["sat"] == pytest.approx(0.5)
    assert m["peak_f"] == 3.0


# -- the fast loop is app.run.loop.run ----------------------------------------------------------
def test_run_1dof_equals_loop_run_in_contact_with_sensor_noise_and_filter():
    sensor = SensorParams(noise_std=0.05, cutoff_hz=100.0, order=2, seed=3)
    fast = run_1dof(exp1_lanes("rubber", sensor=sensor), 0.7)
    ref = run(exp1_lanes("rubber", sensor=sensor), 0.7, 1e-3)
    assert_same_traces(fast, ref)
    assert np.any(fast[0].saturated) and np.any(fast[0].f < 0)  # the run did something


def test_run_1dof_equals_loop_run_with_a_scripted_hand_and_an_elastic_joint():
    motion = BackAndForth()

    def lanes():
        return [
            make_lane(
                v,
                PAPER_GAINS,
                NoContact(),
                (1.0, 1.0),
                0.0,
                ConstantSchedule(0.0),
                hand=SpringHand1D(),
                plant_params=Joint1DOFParams(elastic=True),
            )
            for v in ("psmc2+aff", "spid+aff")
        ]

    fast = run_1dof(lanes(), 2.5, hand_motion=motion)
    ref_lanes = lanes()

    def before_step(t, k):
        for lane in ref_lanes:
            lane.plant.hand_target = motion.target(t)

    assert_same_traces(fast, run(ref_lanes, 2.5, 1e-3, before_step=before_step))
    assert np.max(np.abs(fast[0].f)) > 5.0


def test_run_1dof_stops_a_diverged_lane_when_asked():
    lane = make_lane(
        "psmc",
        PAPER_GAINS,
        NoContact(),
        (1.0, 1.0),
        0.0,
        ConstantSchedule(5.0),
        plant_params=Joint1DOFParams(coulomb=0.0, speed_limit=0.05),
    )
    tr = run_1dof([lane], 2.0, on_diverge="stop")[0]
    assert lane.diverged and "diverged_at" in tr.extra
    assert np.isnan(tr.f[-1, 0])


# -- command line ---------------------------------------------------------------------------
@pytest.mark.parametrize("module", [exp1, exp2, exp3])
def test_experiment_cli_writes_json_png_and_rrd(module, tmp_path, capsys):
    out = tmp_path / "out"
    rrd = tmp_path / "run.rrd"
    code = module.main(["--quick", "--out", str(out), "--rrd", str(rrd), "--no-progress"])
    assert code == 0
    printed = capsys.readouterr().out
    assert "scheme" in printed and "wrote json" in printed
    data = json.loads((out / f"{module.NAME}.json").read_text())
    assert data["experiment"] == module.NAME and data["metrics"]
    png = (out / f"{module.NAME}.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 20000
    assert rrd.stat().st_size > 1000


@pytest.mark.parametrize("bad", ["-1", "nan", "1e9"])
def test_experiment_cli_rejects_a_bad_duration_in_one_line(bad, capsys):
    assert exp1.main(["--duration", bad, "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "duration" in err and "allowed" in err


def test_experiment_cli_plant_options(capsys):
    assert exp3.main(["--quick", "--mass", "-1", "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "mass" in err and "allowed" in err
    res = exp3.run(duration=2.5, progress=False, plant=Joint1DOFParams(mass=6.0))
    assert res.params["plant"]["mass"] == 6.0


# -- the paper's claims ---------------------------------------------------------------------
@pytest.fixture(scope="module")
def e1():
    return exp1.run(progress=False)


@pytest.fixture(scope="module")
def e2():
    return exp2.run(progress=False)


@pytest.fixture(scope="module")
def e3():
    return exp3.run(progress=False)


AFF_PAIRS = [("psmc2+aff", "psmc2"), ("psmc+aff", "psmc"), ("spid+aff", "spid")]


def _aff_better(rows, aff, plain):
    a, b = rows[LABELS[aff]], rows[LABELS[plain]]
    return a["lost"] <= b["lost"] - 0.05 and a["rms_err"] <= 0.8 * b["rms_err"], (a, b)


@pytest.mark.slow
@pytest.mark.parametrize("aff, plain", AFF_PAIRS)
def test_exp1_pole_aff_loses_contact_less_and_tracks_better(e1, aff, plain):
    ok, (a, b) = _aff_better(e1.metrics["pole"], aff, plain)
    assert ok, (a, b)


RUBBER_AFF_REASON = (
    "Exp. I on rubber (m = b = 1), 4 s, lost / rms err [N]: PSMC2+AFF 0.000/1.77 vs PSMC2 "
    "0.000/1.70; PSMC+AFF 0.85/49.8 vs PSMC 0.87/22.0; SPID+AFF 0.86/18.6 vs SPID 0.86/20.2. "
    "With the 10 kg rigid plant J decides: every J = 0 scheme falls into a bouncing limit "
    "cycle with or without AFF, every J > 0 scheme holds contact with or without it, so "
    "AFF's gain on the rubber is below the 0.05 / 20 % margins"
)


@pytest.mark.slow
@pytest.mark.parametrize(
    "aff, plain",
    [
        pytest.param(a, p, marks=pytest.mark.xfail(strict=True, reason=RUBBER_AFF_REASON))
        for a, p in AFF_PAIRS
    ],
)
def test_exp1_rubber_aff_loses_contact_less_and_tracks_better(e1, aff, plain):
    ok, (a, b) = _aff_better(e1.metrics["rubber"], aff, plain)
    assert ok, (a, b)


@pytest.mark.slow
@pytest.mark.parametrize("psmc2, psmc", [("psmc2+aff", "psmc+aff"), ("psmc2", "psmc")])
def test_exp1_rubber_psmc2_jump_at_reaching_to_sliding_is_much_smaller(e1, psmc2, psmc):
    rows = e1.metrics["rubber"]
    j2, j1 = rows[LABELS[psmc2]]["max_jump"], rows[LABELS[psmc]]["max_jump"]
    assert j1 > 3.0  # PSMC really jumps (Fig. 6) ...
    assert j2 < 0.2 * j1, (j2, j1)  # ... and PSMC2 does not


def _exp2(e2, env, sweep):
    group = f"{env}/{sweep}"
    return [e2.metrics[group][tr.name] for tr in e2.traces[group]]


@pytest.mark.slow
def test_exp2_rubber_larger_M_reduces_oscillation_and_bouncing(e2):
    m0, m5, m10 = _exp2(e2, "rubber", "M")
    assert m5["osc"] < 0.97 * m0["osc"] and m10["osc"] < 0.97 * m5["osc"], (m0, m5, m10)
    assert m0["bounces"] >= m5["bounces"] >= m10["bounces"]
    assert m10["peak_f"] < m0["peak_f"]


@pytest.mark.slow
@pytest.mark.xfail(
    strict=True,
    reason=(
        "Exp. II on the pole (m = b = 5): every M bounces with growing amplitude (4 bounces in "
        "3 s, out of contact 97 %, osc 53.5 / 45.0 / 52.4 N for M = 0 / 5 / 10): the 10 kg robot "
        "hits the 2e5 N/m pole at 0.14 m/s and the 5 kg virtual object is kicked away at ~4x "
        "the robot's rebound speed; larger M does not help"
    ),
)
def test_exp2_pole_larger_M_reduces_oscillation_and_bouncing(e2):
    m0, m5, m10 = _exp2(e2, "pole", "M")
    assert m10["osc"] < 0.8 * m0["osc"] and m10["bounces"] < m0["bounces"], (m0, m10)


@pytest.mark.slow
def test_exp2_rubber_larger_J_reduces_bouncing(e2):
    j0, j2, j4 = _exp2(e2, "rubber", "J")
    assert j0["bounces"] >= j2["bounces"] >= j4["bounces"] and j4["bounces"] < j0["bounces"]
    assert j4["lost"] < j2["lost"] < j0["lost"], (j0, j2, j4)
    assert j4["osc"] < 0.5 * j0["osc"]


@pytest.mark.slow
def test_exp3_peak_force_order_spid_psmc_psmc2(e3):
    r = e3.metrics["hand"]
    p2, p1, ps = (r[LABELS[v]]["peak_f"] for v in ("psmc2+aff", "psmc+aff", "spid+aff"))
    assert p2 < 0.9 * p1 and p1 < 0.95 * ps, (p2, p1, ps)


@pytest.mark.slow
@pytest.mark.xfail(
    strict=True,
    reason=(
        "Exp. III: peak |f| SPID+AFF 92 N vs PSMC2+AFF 56 N = 1.65x, not 'several times' "
        "(>= 2.5x): "
        "the 10 kg arm's inertia at 1 Hz (M_r w^2 A ~ 60 N) dominates every scheme's force, and "
        "the hand's 100 N cap bounds SPID's"
    ),
)
def test_exp3_spid_peak_force_is_several_times_psmc2s(e3):
    r = e3.metrics["hand"]
    assert r[LABELS["spid+aff"]]["peak_f"] >= 2.5 * r[LABELS["psmc2+aff"]]["peak_f"]


@pytest.mark.slow
def test_exp3_psmc2_force_is_the_smoothest(e3):
    r = e3.metrics["hand"]
    rough = {v: r[LABELS[v]]["roughness"] for v in ("psmc2+aff", "psmc+aff", "spid+aff")}
    assert rough["psmc2+aff"] < 0.8 * min(rough["psmc+aff"], rough["spid+aff"]), rough
    assert r[LABELS["psmc2+aff"]]["rms_f"] < 0.8 * r[LABELS["psmc+aff"]]["rms_f"]
