"""The app's Logs tab (headless, as tests/test_map_tab.py): load a log, replay it, fit the
plant, apply it; a bad log is refused with the reader's message and the simulation goes on
unchanged."""

from __future__ import annotations

import time

import numpy as np
import pytest
from browser_util import wait_until

from app.io.presets import load_preset
from app.logs.csvlog import write_csv
from app.logs.record import RecordOptions, record

TRUE_COULOMB = [3.6, 5.0, 2.4, 0.8, 1.2, 0.9]


@pytest.fixture(scope="module")
def app(tuner_app):
    with tuner_app(load_preset("default"), running=True) as tuner:
        yield tuner


def _plant_of(preset):
    return {k: (list(v) if isinstance(v, (list, tuple)) else v) for k, v in preset.plant.items()}


def test_a_bad_log_is_refused_and_the_simulation_goes_on(app, tmp_path):
    tab, sim = app.logs_tab, app.sim
    before = sim.to_preset().to_dict()
    t0 = sim.t
    bad = b"t,q1,q2,q3,q4,q5,q6,tau1,tau2,tau3,tau4,tau5,tau6\n" + b"\n".join(
        (f"{k * 1e-3},{'nan' if k == 3 else 0},0,0,0,0,0,0,0,0,0,0,0").encode()
        for k in range(6))
    n = len(app.messages)
    app.guarded(lambda e: tab.load_bytes("bad.csv", bad))(None)
    assert app.messages[n][0] == "Refused"
    assert app.messages[n][1] == "bad.csv: q1 is NaN or infinite at sample 3 (t = 0.003 s)"
    one_joint = b"t,q1,tau1\n0,0,0\n0.001,0,0\n0.002,0,0\n"
    with pytest.raises(ValueError, match="the log has 1 joint"):
        tab.load_bytes("one.csv", one_joint)
    assert tab.log is None and tab.replay_button.disabled
    assert sim.to_preset().to_dict() == before
    wait_until(lambda: sim.t > t0 + 0.05, 30, "the simulation to keep running")


def test_load_replay_fit_and_apply(app, tmp_path):
    tab, sim = app.logs_tab, app.sim
    running = sim.to_preset()
    truth = running.replace(plant={**running.plant, "coulomb": tuple(TRUE_COULOMB)})
    log = record(truth, RecordOptions(duration=3.0))
    path = write_csv(log, tmp_path / "arm.csv")
    tab.load_bytes("arm.csv", path.read_bytes())
    assert tab.log.n_joints == 6 and not tab.replay_button.disabled
    tab.start("replay")
    wait_until(lambda: not tab.busy, 120, "the replay")
    res = tab.replay_result
    # the running preset's friction is not the log's: the replay drifts, by a measurable amount
    assert res is not None and np.all(np.isfinite(res.sim_q)) and res.rms["p"].max() > 1e-4
    assert tab.image.visible and "RMS" in tab.result_text.content
    tab.start("fit")
    wait_until(lambda: not tab.busy, 300, "the fit")
    fr = tab.fit_result
    assert fr is not None, tab.status.content
    np.testing.assert_allclose(fr.estimate["coulomb"], TRUE_COULOMB, rtol=1e-4)
    assert not tab.apply_button.disabled and "coulomb" in tab.result_text.content
    tab._on_apply(None)
    time.sleep(0.2)
    np.testing.assert_allclose(_plant_of(sim.to_preset())["coulomb"], TRUE_COULOMB, rtol=1e-4)
