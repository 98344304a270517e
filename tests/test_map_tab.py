"""The web app's Map tab, headless: the base joint as the 1-DOF robot (to_1dof_preset),
a map computed in worker processes while the simulation keeps running, the current gains
as the marker, a picked cell loaded into the sliders, and refusals as notifications."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from browser_util import wait_until

from app.io.base_joint import to_1dof_preset
from app.io.presets import for_robot, load_preset
from app.map.axes import apply, parse_axis
from app.map.compute import compute_map
from controllers import GAIN_FIELDS


# -- the base joint as the 1-DOF robot ------------------------------------------------------
@pytest.mark.parametrize("name", ["exp1-pole", "exp1-rubber", "exp2", "exp3"])
def test_to_1dof_preset_inverts_the_base_joint_translation(name):
    one = load_preset(name)
    back = to_1dof_preset(for_robot(one, "ur5"))
    assert back.plant["kind"] == "joint1dof"
    for n in GAIN_FIELDS:
        assert getattr(back.gains, n) == pytest.approx(getattr(one.gains, n), rel=1e-12), n
    assert back.virtual_object.m == pytest.approx(one.virtual_object.m, rel=1e-12)
    assert back.virtual_object.b == pytest.approx(one.virtual_object.b, rel=1e-12)
    for key in ("mass", "coulomb", "viscous"):
        assert back.plant[key] == pytest.approx(one.plant[key], rel=1e-9), key
    assert back.environment["kind"] == one.environment["kind"]
    for key in ("stiffness", "damping"):
        if key in one.environment:
            assert back.environment[key] == pytest.approx(one.environment[key]), key
    assert back.scenario.f_d_switch == pytest.approx(one.scenario.f_d_switch)
    assert back.scenario.f_d == pytest.approx(one.scenario.f_d)
    assert back.scenario.hand_motion == one.scenario.hand_motion
    assert back.plant["radius"] == pytest.approx(0.62, abs=0.01)  # the UR5's arc


def test_the_app_state_maps_like_the_1dof_preset():
    """A map of the translated state equals the map of the 1-DOF preset it came from."""
    one = load_preset("exp1-rubber")
    back = to_1dof_preset(for_robot(one, "ur5"))

    x, y = parse_axis("K:2e4:2e5:3", True, one), parse_axis("m:0.3:3:3", True, one)
    a = compute_map(one, x, y, ["psmc2+aff"], 1.0, executor="serial")
    b = compute_map(back, x, y, ["psmc2+aff"], 1.0, executor="serial")
    assert (a.labels["psmc2+aff"] == b.labels["psmc2+aff"]).all()
    np.testing.assert_allclose(b.metrics["psmc2+aff"]["rms_err"], a.metrics["psmc2+aff"]["rms_err"],
                               rtol=1e-6)
    # joint-space (the default preset): joint 1's gains over the arc, no environment
    default = to_1dof_preset(load_preset("default"))
    r = default.plant["radius"]
    assert default.gains.K == pytest.approx(30000.0 / r**2)
    assert default.environment["kind"] == "none"
    assert apply(default, {"K": 5e4}).gains.K == 5e4


# -- the tab in the app ---------------------------------------------------------------------
@pytest.fixture(scope="module")
def app(tuner_app):
    with tuner_app(load_preset("exp1-rubber"), running=True) as tuner:
        yield tuner


def _compute(tab, x=("K", 1e4, 3e5, 6), y=("L", 1e4, 3e5, 5), duration=1.0):
    for axis, (name, lo, hi, n) in (("x", x), ("y", y)):
        tab.axis_dropdowns[axis].value = name
        tab.low_numbers[axis].value, tab.high_numbers[axis].value = lo, hi
        tab.count_numbers[axis].value = n
    tab.duration_number.value = duration
    tab._on_compute(None)


def test_compute_runs_beside_the_simulation_and_marks_the_current_gains(app):
    tab = app.map_tab
    sim = app.sim
    assert sim.mode == "base_joint"  # the 1-DOF preset runs on the arm's base joint
    t0 = sim.t
    _compute(tab)
    assert tab.busy and tab.progress.visible and tab.compute_button.disabled
    with pytest.raises(ValueError, match="being computed"):
        tab._on_compute(None)
    wait_until(lambda: not tab.busy, 180, "the map to finish")
    assert sim.t > t0 + 0.5  # the simulation ran on meanwhile (it plays in real time)
    res = tab.result
    assert res is not None and res.labels[sim.variant].shape == (5, 6)
    assert "stable" in tab.status.content and not tab.progress.visible
    assert tab.image.visible and tab.image.image.shape[2] == 3 and tab.image.image.shape[0] > 200
    # the same map as the CLI's on the translated preset
    ref = compute_map(tab.preset, res.x, res.y, [sim.variant], 1.0, executor="serial")
    assert (ref.labels[sim.variant] == res.labels[sim.variant]).all()
    # the marker: the arm's joint-1 gains over the arc radius, following the sliders
    r = tab.preset.plant["radius"]
    kx, ly = tab.current_point()
    assert kx == pytest.approx(float(np.ravel(sim.gains.K)[0]) / r**2)
    assert kx == pytest.approx(60000.0, rel=1e-9) and ly == pytest.approx(90000.0, rel=1e-9)
    before = tab.image.image.copy()
    sim.set_gains(K=float(np.ravel(sim.gains.K)[0]) * 2.0)
    wait_until(lambda: not np.array_equal(tab.image.image, before), 30, "the marker to move")
    assert tab.current_point()[0] == pytest.approx(120000.0, rel=1e-9)


def test_a_picked_cell_loads_into_the_sliders(app):
    tab, sim = app.map_tab, app.sim
    if tab.result is None:
        _compute(tab)
        wait_until(lambda: not tab.busy, 180, "the map to finish")
    res = tab.result
    tab.pick_sliders["x"].value, tab.pick_sliders["y"].value = 2, 3
    tab._on_load(None)
    r = tab.preset.plant["radius"]
    assert float(np.ravel(sim.gains.K)[0]) == pytest.approx(res.x.values[2] * r * r)
    assert float(np.ravel(sim.gains.L)[0]) == pytest.approx(res.y.values[3] * r * r)
    assert app.sliders["K"].value == pytest.approx(res.x.values[2] * r * r)
    assert tab.current_point() == pytest.approx((res.x.values[2], res.y.values[3]))
    assert "cell (2, 3)" in tab.cell_text.content
    assert res.labels[sim.variant][3, 2] in tab.cell_text.content


def test_m_b_maps_load_the_virtual_object_and_bad_input_is_refused(app):
    tab, sim = app.map_tab, app.sim
    _compute(tab, x=("m", 0.2, 4.0, 3), y=("b", 0.2, 4.0, 3), duration=0.6)
    wait_until(lambda: not tab.busy, 180, "the m × b map")
    tab.load_cell(2, 0)
    r = tab.preset.plant["radius"]
    assert float(np.ravel(sim.virtual_object.m)[0]) == pytest.approx(4.0 * r * r)
    assert float(np.ravel(sim.virtual_object.b)[0]) == pytest.approx(0.2 * r * r)
    with pytest.raises(ValueError, match="not on the m axis"):
        tab.load_cell(7, 0)
    tab.axis_dropdowns["x"].value = "K"
    tab.low_numbers["x"].value = 5e5
    with pytest.raises(ValueError, match="need finite LOW < HIGH"):
        tab._on_compute(None)
    tab.low_numbers["x"].value = 1e4
    tab.axis_dropdowns["y"].value = "K"
    with pytest.raises(ValueError, match="both axes are K"):
        tab._on_compute(None)
    # through the guarded callback a refusal is a notification, not an error
    n = len(app.messages)
    app.guarded(lambda e: tab._on_compute(e))(None)
    assert app.messages[n][0] == "Refused" and "both axes are K" in app.messages[n][1]
    tab.axis_dropdowns["y"].value = "mass"
    _compute(tab, x=("K", 2e4, 2e5, 2), y=("mass", 5.0, 15.0, 2), duration=0.5)
    wait_until(lambda: not tab.busy, 180, "the K × mass map")
    with pytest.raises(ValueError, match="mass is not a slider"):
        tab.load_cell(0, 0)
    assert dataclasses.is_dataclass(tab.preset)
