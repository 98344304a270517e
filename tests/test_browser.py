"""The web app in a real browser: Debian's chromium driven by playwright.

chromium renders WebGL in software (swiftshader), which is enough to see the arm.
If ``/usr/bin/chromium`` is missing these tests FAIL (CI installs it); they never skip.
Screenshots go to ``$PSMC_SCREENSHOT_DIR`` (default ``<tmp>/psmc-screenshots``).
"""

from __future__ import annotations

import re
import time

import numpy as np
import pytest
import viser
from browser_util import (
    VIEWPORT,
    canvas_screenshot,
    free_port,
    label_row,
    pixel_variance,
    screenshot_dir,
    visible_input,
    wait_until,
)

pytestmark = pytest.mark.browser

#: Grey-level variance of the scene area above which the 3D view is "not blank".
#: Calibrated by test_harness_variance_tells_blank_from_drawn: an empty viser scene gives
#: < 1, a single 0.5 m box ~200.
NOT_BLANK_VARIANCE = 20.0


@pytest.fixture
def page(browser):
    context = browser.new_context(viewport=VIEWPORT)
    pg = context.new_page()
    yield pg
    context.close()


def scene_variance(page) -> float:
    return pixel_variance(canvas_screenshot(page))


# =========================================================================== harness


def test_harness_variance_tells_blank_from_drawn(page):
    """The not-blank measure must fail on an empty scene and pass once something is drawn,
    and the panel helpers must find and edit a slider (else the app tests prove nothing)."""
    server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    try:
        # viser's default HDRI environment map costs ~9 s of software rendering on the
        # first lit mesh; the harness does not need it.
        server.scene.configure_environment_map(hdri=None)
        slider = server.gui.add_slider("K", min=0.0, max=100.0, step=1.0, initial_value=10.0)
        server.gui.add_slider("KK", min=0.0, max=1.0, step=0.1, initial_value=0.5)
        page.goto(f"http://127.0.0.1:{server.get_port()}/")
        row = label_row(page, "K")
        row.wait_for(timeout=30_000)
        time.sleep(1.0)  # let the (empty) scene render a few frames
        blank = scene_variance(page)
        assert blank < NOT_BLANK_VARIANCE / 10, f"empty scene has variance {blank:.2f}"
        server.scene.add_box("/box", dimensions=(0.5, 0.5, 0.5), color=(200, 30, 30))
        drawn = wait_until(lambda: (v := scene_variance(page)) > NOT_BLANK_VARIANCE and v,
                           20, "the box to be drawn")
        assert drawn > 10 * blank
        # exact-label lookup: "K", not "KK"
        box = visible_input(row)
        box.fill("42")
        box.press("Enter")
        wait_until(lambda: slider.value == 42.0, 10, "typed value to reach the server")
        page.screenshot(path=str(screenshot_dir() / "harness-box.png"))
    finally:
        server.stop()


# =========================================================================== the app

#: The UR5's meshes render in dark blue-greys: at least ARM_DARK_PIXELS pixels of the 3D
#: view darker than DARK mean the arm is drawn. Measured on this scene (overlays hidden):
#: ~6700 with the arm, ~150 with the arm's nodes hidden (the grid's darkest lines).
DARK, ARM_DARK_PIXELS = 120, 2000
GAIN_LABELS = ("K [N·m/rad]", "B [N·m·s/rad]", "L [N·m/(rad·s)]", "M [kg·m²]", "H [s]",
               "J [s²]", "F [N·m]")


@pytest.fixture(scope="module")
def app_page(browser, served):
    """One tab on the app, shared by the tests below (in file order)."""
    context = browser.new_context(viewport=VIEWPORT)
    pg = context.new_page()
    pg.set_default_timeout(60_000)
    pg.goto(f"http://127.0.0.1:{served.server.get_port()}/")
    # serve() starts playing. Paused, nothing in the scene changes, so the page idles
    # between the test's actions (software WebGL redraws the moving arm at ~1-3 frames/s
    # on 2 busy cores, and every playwright action waits for frames). The last test
    # starts the motion from the page itself.
    served.sim.pause()
    yield pg
    context.close()


def dark_pixels(png: bytes, level: int = DARK) -> int:
    import io

    from PIL import Image

    return int((np.asarray(Image.open(io.BytesIO(png)).convert("L")) < level).sum())


#: Labels of the rows that hold a slider (one DOM query: every playwright round trip
#: costs a frame, and software WebGL draws the arm at ~1-3 frames/s on this machine).
SLIDER_LABELS_JS = """() => Array.from(document.querySelectorAll('[role=slider]')).map(th => {
  const row = th.closest('.mantine-Flex-root[style*="align-items"]') || th.parentElement;
  const lab = row ? row.querySelector('label') : null;
  return lab ? lab.textContent.trim() : null; })"""


def test_page_loads_with_the_gain_sliders(app_page):
    label_row(app_page, "K [N·m/rad]").wait_for(state="visible")
    labels = app_page.evaluate(SLIDER_LABELS_JS)
    assert [x for x in labels if x in GAIN_LABELS] == list(GAIN_LABELS), labels


def test_3d_canvas_shows_the_arm(app_page):
    """Poll until the meshes are drawn: the scene area is not blank and holds the arm."""
    shots = {}

    def drawn():
        png = canvas_screenshot(app_page)
        shots["v"], shots["dark"] = pixel_variance(png), dark_pixels(png)
        return shots["v"] > NOT_BLANK_VARIANCE and shots["dark"] > ARM_DARK_PIXELS

    wait_until(drawn, 90, "the arm to be rendered", interval=0.5,
               on_fail=lambda: f"last variance {shots.get('v')}, dark pixels {shots.get('dark')}")
    app_page.screenshot(path=str(screenshot_dir() / "app-default.png"), timeout=60_000)


def test_slider_in_the_page_changes_the_gain_on_the_server(app_page, served):
    """Typing into K's box and pressing the arrow key on F's slider (joint selector on
    "all joints") scale that gain on every joint of the running servo: the largest joint
    takes the value, Table I's per-joint ratios stay."""
    sim = served.sim

    def every_joint(name: str, gains=None) -> np.ndarray:
        g = sim.gains if gains is None else gains
        return np.broadcast_to(np.asarray(getattr(g, name), float), (sim.dof,)).copy()

    K0 = every_joint("K")
    box = visible_input(label_row(app_page, "K [N·m/rad]"))
    box.fill("45000")
    box.press("Enter")
    wait_until(lambda: every_joint("K").max() == 45000.0, 20, "K = 45000 on the server")
    np.testing.assert_allclose(every_joint("K"), K0 * 45000.0 / K0.max(), rtol=1e-12)
    np.testing.assert_array_equal(every_joint("K", sim.lanes[0].lane.servo.gains),
                                  every_joint("K"))
    F0 = every_joint("F")
    f_shown, step = served.sliders["F"].value, served.sliders["F"].step
    assert f_shown == F0.max()
    thumb = label_row(app_page, "F [N·m]").get_by_role("slider")
    thumb.focus()
    thumb.press("ArrowRight")  # one step up from the value shown
    wait_until(lambda: every_joint("F").max() == pytest.approx(f_shown + step), 20,
               f"F = {f_shown + step} on the server",
               on_fail=lambda: f"F = {sim.gains.F}")
    np.testing.assert_allclose(every_joint("F"), F0 * (f_shown + step) / F0.max(), rtol=1e-9)


def test_scripted_hand_motion_started_from_the_page_moves_the_arm(app_page, served):
    """Scenario tab -> pick Exp IV -> start scenario: the hand draws its circle and the
    server-side arm configuration moves."""
    sim = served.sim
    sim.pause()  # (app_page paused it already) "start scenario" must be what plays
    assert not sim.playing
    app_page.get_by_role("tab", name="Scenario").click()
    row = label_row(app_page, "scenario")
    visible_input(row).click()
    app_page.get_by_role("option", name=re.compile("Exp IV")).click()
    wait_until(lambda: "IV" in served.scenario_dropdown.value, 20, "the dropdown choice")
    app_page.get_by_role("button", name="start scenario").click()
    wait_until(lambda: sim.scenario.hand_motion == "circle" and sim.playing, 20,
               "the scenario to start")
    q_start = sim.lanes[0].plant.q.copy()
    wait_until(lambda: np.abs(sim.lanes[0].plant.q - q_start).max() > 1e-2, 60,
               "the arm to move (server-side q)",
               on_fail=lambda: f"t = {sim.t:.2f} s, dq = "
                               f"{np.abs(sim.lanes[0].plant.q - q_start).max():.2e}")
    assert sim.snapshot()["lanes"][0]["hand_target"] is not None
    time.sleep(1.0)  # let the scene catch up with the motion for the picture
    app_page.screenshot(path=str(screenshot_dir() / "app-exp4.png"), timeout=60_000)
