"""Dragging the hand's handle in the web app: the arm follows, a dropped tab or a drag end
releases it (unless *hold*), and the drawing thread never undoes a drag."""

from __future__ import annotations

import numpy as np
from app_util import lane_snap
from browser_util import wait_until


def test_app_dragging_the_handle_moves_the_arm_and_a_dropped_tab_releases_it(tuner):
    """A drag of the hand handle from a tab puts the hand target there; the hand force
    appears and the arm follows; when the tab disconnects mid-drag the hand lets go."""
    sim, app = tuner.sim, tuner.app
    tab = tuner.client()
    home = app.home_world()
    np.testing.assert_allclose(app.handle.position, home, atol=1e-3)  # handle at the tool
    d = np.array([0.05, 0.0, 0.0])
    tab.drag("/hand", [home + d / 2, home + d], end=False)
    wait_until(lambda: sim.hand_displacement is not None
               and np.allclose(sim.hand_displacement, d, atol=1e-9), 20, "the hand target")
    tool0 = lane_snap(sim)["tool"].copy()
    sim.advance(0.05)
    assert np.linalg.norm(lane_snap(sim)["f_hand"]) > 1.0
    sim.advance(0.95)  # the default preset's hand is a light grip
    snap = lane_snap(sim)
    assert (snap["tool"] - tool0) @ d / np.linalg.norm(d) > 0.02
    tab.close()  # the tab goes away while still dragging
    wait_until(lambda: sim.hand_displacement is None, 20, "the hand to be released")
    sim.single_step(1)
    np.testing.assert_array_equal(lane_snap(sim)["f_hand"], 0.0)
    assert lane_snap(sim)["hand_target"] is None


def test_app_drag_end_releases_unless_hold(tuner):
    sim, app = tuner.sim, tuner.app
    tab = tuner.client()
    home = app.home_world()
    tab.drag("/hand", [home + [0.0, 0.03, 0.0]], end=True)
    wait_until(lambda: sim.hand_displacement is None and app._drag_client is None, 20,
               "release at drag end")
    app.hold_checkbox.value = True
    tab.drag("/hand", [home + [0.0, 0.03, 0.0]], end=True)
    wait_until(lambda: app._drag_client is None and sim.hand_displacement is not None, 20,
               "the drag to end")
    np.testing.assert_allclose(sim.hand_displacement, [0.0, 0.03, 0.0], atol=1e-9)
    app.release_button.value = True  # "release hand"
    assert sim.hand_displacement is None


def test_app_drag_is_not_undone_by_the_drawing_thread(tuner):
    """A drag's first update must reach the sim at the hand's position, even while the
    drawing thread keeps placing the released gizmo on the tool. viser stores the tab's
    position in the handle before it calls back; a callback run later in its thread pool
    could read the tool's position instead (seen in CI: the hand target at the home tool
    point, d = 0). Several grabs, each checked as soon as the sim has a hand target."""
    import threading

    sim, app = tuner.sim, tuner.app
    stop = threading.Event()

    def place_forever():  # the drawing thread at far more than 30 Hz
        while not stop.is_set():
            app._place_handle(sim.snapshot())

    placer = threading.Thread(target=place_forever, daemon=True)
    placer.start()
    tab = tuner.client()
    try:
        for k in range(12):
            d = np.array([0.0, 0.01 * (k + 1), 0.005 * (k % 3)])
            tab.drag("/hand", [app.home_world() + d], end=False)
            wait_until(lambda: sim.hand_displacement is not None, 20, "the hand target")
            got = sim.hand_displacement
            np.testing.assert_allclose(got, d, atol=1e-9, err_msg=f"grab {k}")
            np.testing.assert_allclose(sim.lanes[0].plant.hand_target - sim.lanes[0].home_tool,
                                       d, atol=1e-9, err_msg=f"grab {k}")
            tab.drag("/hand", [], end=True)  # let go: the hand is released
            wait_until(lambda: sim.hand_displacement is None, 20, "the release")
    finally:
        stop.set()
        placer.join(5)
