"""The web app in a real browser: Debian's chromium driven by playwright.

chromium renders WebGL in software (swiftshader), which is enough to see the arm.
If ``/usr/bin/chromium`` is missing these tests FAIL (CI installs it); they never skip.
Screenshots go to ``$PSMC_SCREENSHOT_DIR`` (default ``<tmp>/psmc-screenshots``).
"""

from __future__ import annotations

import time

import pytest
import viser

try:
    from browser_util import (
        VIEWPORT,
        free_port,
        label_row,
        launch_chromium,
        pixel_variance,
        scene_clip,
        screenshot_dir,
        visible_input,
        wait_until,
    )
except ImportError:  # tests/ imported as a package
    from tests.browser_util import (
        VIEWPORT,
        free_port,
        label_row,
        launch_chromium,
        pixel_variance,
        scene_clip,
        screenshot_dir,
        visible_input,
        wait_until,
    )

pytestmark = pytest.mark.browser

#: Grey-level variance of the scene area above which the 3D view is "not blank".
#: Calibrated by test_harness_variance_tells_blank_from_drawn: an empty viser scene gives
#: < 1, a single 0.5 m box ~200.
NOT_BLANK_VARIANCE = 20.0


@pytest.fixture(scope="module")
def browser():
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        b = launch_chromium(pw)
        yield b
        b.close()


@pytest.fixture
def page(browser):
    context = browser.new_context(viewport=VIEWPORT)
    pg = context.new_page()
    yield pg
    context.close()


def scene_variance(page) -> float:
    return pixel_variance(page.screenshot(clip=scene_clip()))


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
