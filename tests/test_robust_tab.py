"""The web app's Robust tab, headless (issue 14, part 6): check robustness in worker
processes while the simulation runs (the same result as robust on the translated preset),
tune with progress and load the tuned gains into the sliders, refusals, and the Map tab's
notice when the scenario has no contact and no force input."""

from __future__ import annotations

import numpy as np
import pytest
from browser_util import wait_until

from app.io.presets import load_preset, parse_preset, preset_to_toml
from app.robust.compute import compute_robust
from app.server import robust_tab


@pytest.fixture(scope="module")
def app(tuner_app):
    with tuner_app(load_preset("exp1-rubber"), running=True) as tuner:
        yield tuner


def _box(tab, samples=5, **ranges):
    for name in robust_tab.FACTORS:
        lo, hi = ranges.get(name, (1.0, 1.0))
        tab.from_numbers[name].value, tab.to_numbers[name].value = lo, hi
    tab.samples_number.value = samples


def test_check_runs_beside_the_simulation_and_equals_robust(app):
    tab, sim = app.robust_tab, app.sim
    _box(tab, mass=(0.6, 1.0), contact=(0.5, 2.0))
    t0 = sim.t
    tab._on_check(None)
    assert tab.busy and tab.check_button.disabled
    with pytest.raises(ValueError, match="running"):
        tab._on_check(None)
    wait_until(lambda: not tab.busy, 180, "the check to finish")
    assert sim.t > t0 + 0.2  # the simulation ran on meanwhile
    res = tab.result
    assert res is not None and "% stable" in tab.status.content
    preset, box, samples = tab.setup()
    assert box == {"mass": (0.6 * preset.plant["mass"], preset.plant["mass"]),
                   "rubber_factor": (0.5, 2.0)}
    ref = compute_robust(preset, box, samples, [sim.variant], None, "serial")
    assert ref.labels == res.labels
    assert f"{100 * ref.fraction(sim.variant)['stable']:.0f}% stable" in tab.status.content


def test_tune_shows_progress_and_loads_the_tuned_gains(app):
    tab, sim = app.robust_tab, app.sim
    _box(tab, samples=3, coulomb=(0.5, 1.5))
    tab.budget_number.value = 4
    tab._on_tune(None)
    wait_until(lambda: not tab.busy, 300, "the tuner to finish")
    assert tab.tuned is not None and tab.load_button.visible
    assert "held-out" in tab.status.content
    tab.load_tuned()
    r = tab._preset().plant["radius"]
    best = tab.tuned["best"]["gains"]
    assert float(np.ravel(sim.gains.K)[0]) == pytest.approx(best["K"] * r * r)
    assert float(np.ravel(sim.gains.H)[0]) == pytest.approx(best["H"])
    assert float(np.ravel(sim.virtual_object.m)[0]) == pytest.approx(best["m"] * r * r)
    assert app.sliders["K"].value == pytest.approx(best["K"] * r * r)


def test_bad_ranges_are_refused(app):
    tab = app.robust_tab
    _box(tab, mass=(1.0, 0.5))
    with pytest.raises(ValueError, match="from <= to"):
        tab._on_check(None)
    _box(tab)
    with pytest.raises(ValueError, match="nothing varies"):
        tab._on_check(None)
    _box(tab, mass=(0.6, 1.0), samples=1)
    with pytest.raises(ValueError, match="corners"):
        tab._on_check(None)


def test_map_tab_notice_without_contact_and_its_offer(app):
    sim, notice = app.sim, app.map_tab.notice
    assert notice.update() is False  # exp1-rubber: contact and f_d
    sim.apply_preset(load_preset("default"))  # free space, nothing scripted
    assert notice.update() is True and notice.text.visible and notice.button.visible
    assert "no contact" in notice.text.content
    notice._on_load(None)
    assert sim.preset.name == "arm-base-joint" and notice.update() is False
    assert not notice.button.visible


def test_ranges_start_from_the_preset_table():
    p = parse_preset(preset_to_toml(load_preset("exp1-pole"))
                     + "\n[uncertainty]\nmass = [6, 10]\nstiffness = [1e5, 4e5]\n")
    f = robust_tab.factors_from_table(p)
    assert f["mass"] == (0.6, 1.0) and f["contact"] == (0.5, 2.0)
    assert f["coulomb"] == robust_tab.FACTORS["coulomb"][1]  # not in the table: the default
    box = robust_tab.box_from_factors(p, f)
    assert box["mass"] == (6.0, 10.0) and box["stiffness"] == (1e5, 4e5)
