"""The panel keeps per-joint tuning (Table I) and shows the preset that is loaded.

* With "all joints" selected a gain slider shows the largest joint's value and moving it
  scales every joint by one factor: the per-joint ratios survive, even through 0.
* "revert to preset" puts the loaded preset's gains and virtual object back, live.
* The preset dropdown reads the loaded preset (it used to read the first name in the list).
"""

from __future__ import annotations

import numpy as np
import pytest
from browser_util import FakeViserClient, wait_until

from app.io.presets import load_preset


def per_joint(v, dof):
    return np.broadcast_to(np.asarray(v, float), (dof,)).copy()


@pytest.fixture(scope="module")
def tuner(tuner_app):
    with tuner_app(start_thread=False) as app:
        yield app


@pytest.fixture
def app(tuner):
    tuner.sim.revert_to_preset()
    tuner.joint_dropdown.value = "all joints"
    tuner.sync_panel()
    return tuner


def test_preset_dropdown_shows_the_loaded_preset(app):
    assert app.sim.preset.name == "default"
    assert app.preset_dropdown.value == "default"
    assert "arm-base-joint" in app.preset_dropdown.options  # it is not merely the only one
    app.sim.apply_preset(load_preset("exp4"))
    app.sync_panel()
    assert app.preset_dropdown.value == "exp4"
    app.sim.apply_preset(load_preset("default"))
    app.sync_panel()
    assert app.preset_dropdown.value == "default"


def test_all_joints_slider_scales_and_keeps_table_one_ratios(app):
    sim = app.sim
    K0 = per_joint(sim.gains.K, sim.dof)
    assert np.ptp(K0) > 0  # Table I: per-joint
    assert app.sliders["K"].value == K0.max()
    assert "K" in app.mixed_note.content and "F" in app.mixed_note.content
    app.sliders["K"].value = 50000.0
    K1 = per_joint(sim.gains.K, sim.dof)
    np.testing.assert_allclose(K1, K0 * 50000.0 / K0.max(), rtol=1e-15)
    np.testing.assert_allclose(per_joint(sim.lanes[0].lane.servo.gains.K, sim.dof), K1)
    assert app.sliders["K"].value == pytest.approx(50000.0)
    # through zero and back: the ratios are remembered, not flattened
    app.sliders["K"].value = 0.0
    assert np.all(per_joint(sim.gains.K, sim.dof) == 0.0)
    app.sliders["K"].value = 20000.0
    np.testing.assert_allclose(per_joint(sim.gains.K, sim.dof), K0 * 20000.0 / K0.max(),
                               rtol=1e-12)
    # a scalar field (H) is simply set
    app.sliders["H"].value = 0.25
    assert sim.gains.H == 0.25


def test_all_joints_virtual_object_scales_too(app):
    sim = app.sim
    m0 = per_joint(sim.virtual_object.m, sim.dof)
    assert np.ptp(m0) > 0
    assert app.vo_numbers["m"].value == m0.max()
    app.vo_numbers["m"].value = 1.0
    m1 = per_joint(sim.virtual_object.m, sim.dof)
    np.testing.assert_allclose(m1, m0 / m0.max(), rtol=1e-15)
    np.testing.assert_allclose(per_joint(sim.lanes[0].lane.admittance.m, sim.dof), m1)


def test_one_joint_selected_edits_that_joint_only(app):
    sim = app.sim
    K0 = per_joint(sim.gains.K, sim.dof)
    app.joint_dropdown.value = app.joint_dropdown.options[2]  # joint 2
    app.sync_panel()
    assert app.sliders["K"].value == K0[1]
    assert app.mixed_note.content == ""
    app.sliders["K"].value = 1234.0
    K1 = per_joint(sim.gains.K, sim.dof)
    assert K1[1] == 1234.0
    np.testing.assert_array_equal(np.delete(K1, 1), np.delete(K0, 1))
    app.vo_numbers["b"].value = 0.9
    b = per_joint(sim.virtual_object.b, sim.dof)
    assert b[1] == 0.9 and b[0] == 0.3


def test_revert_to_preset_restores_gains_and_virtual_object_live(app):
    sim = app.sim
    preset = load_preset("default")
    sim.hand_displacement = [0.05, 0.0, 0.0]
    sim.advance(0.2)
    q_before = sim.snapshot()["lanes"][0]["q"]
    app.sliders["K"].value = 1000.0
    app.sliders["F"].value = 2.0
    app.vo_numbers["b"].value = 3.0
    assert per_joint(sim.gains.F, sim.dof).max() == 2.0
    app.controller_tab._on_revert(None)
    for name in ("K", "B", "L", "M", "H", "J", "F"):
        np.testing.assert_array_equal(
            per_joint(getattr(sim.gains, name), sim.dof),
            per_joint(getattr(preset.gains, name), sim.dof), err_msg=name)
        np.testing.assert_array_equal(
            per_joint(getattr(sim.lanes[0].lane.servo.gains, name), sim.dof),
            per_joint(getattr(preset.gains, name), sim.dof), err_msg=name)
    np.testing.assert_array_equal(per_joint(sim.lanes[0].lane.admittance.b, sim.dof),
                                  per_joint(preset.virtual_object.b, sim.dof))
    assert app.sliders["F"].value == per_joint(preset.gains.F, sim.dof).max()
    assert not np.array_equal(sim.snapshot()["lanes"][0]["q"], np.zeros(6))
    np.testing.assert_array_equal(sim.snapshot()["lanes"][0]["q"], q_before)  # live: no reset
    sim.hand_displacement = None


def test_a_gizmo_update_after_the_drag_ended_does_not_grab_the_arm_again(app):
    """The page throttles its drag updates; one may arrive after the drag's end. It must
    not put the hand back on the arm after the release."""
    sim = app.sim
    tab = FakeViserClient(app.server.get_port())
    try:
        wait_until(lambda: app.server.get_clients(), 20, "the tab to connect")
        home = app.home_world()
        tab.drag("/hand", [home + [0.02, 0.0, 0.0], home + [0.04, 0.0, 0.0]])
        wait_until(lambda: app._drag_client is None and sim.hand_displacement is None, 20,
                   "the drag to end")
        from viser import _messages as m

        tab.send(m.TransformControlsUpdateMessage(name="/hand", wxyz=(1.0, 0.0, 0.0, 0.0),
                                                  position=tuple(home + [0.06, 0.0, 0.0])))
        # messages of one tab are handled in order: once this edit is seen, so was the update
        tab.set_gui(app.sliders["H"]._impl.uuid, 0.21)
        wait_until(lambda: sim.gains.H == 0.21, 20, "the edit sent after the late update")
        assert sim.hand_displacement is None and app._drag_client is None
        tab.drag("/hand", [home + [0.0, 0.03, 0.0]], end=False)  # a new drag still works
        wait_until(lambda: sim.hand_displacement is not None, 20, "the new drag")
        np.testing.assert_allclose(sim.hand_displacement, [0.0, 0.03, 0.0], atol=1e-9)
    finally:
        tab.close()
    wait_until(lambda: sim.hand_displacement is None, 20, "the release on disconnect")
