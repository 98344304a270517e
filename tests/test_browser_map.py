"""The Map tab in a real browser (Debian's chromium via playwright): open the tab, set the
axes, press *compute map*, see the heatmap drawn while the simulation keeps running, pick
a cell with the sliders and load it into the gain sliders. A screenshot is saved
(``$PSMC_SCREENSHOT_DIR``, default ``<tmp>/psmc-screenshots/app-map.png``)."""

from __future__ import annotations

import numpy as np
import pytest
from browser_util import (
    app_tab,
    label_row,
    screenshot_dir,
    served_app,
    type_into,
    visible_input,
    wait_until,
)

pytestmark = pytest.mark.browser

#: The heatmap <img> of the Map tab: its size as the browser decoded it.
IMAGE_JS = """() => Array.from(document.querySelectorAll('img'))
  .filter(i => i.naturalWidth >= 200 && i.offsetParent !== null)
  .map(i => [i.naturalWidth, i.naturalHeight])"""


@pytest.fixture(scope="module")
def served():
    with served_app(preset="exp1-pole") as app:
        yield app


def test_map_tab_computes_shows_the_heatmap_and_loads_a_cell(served):
    tab, sim = served.map_tab, served.sim
    with app_tab(served) as page:
        page.get_by_role("tab", name="Map").click()
        type_into(page, "x from", "3000")
        type_into(page, "x to", "3000000")
        type_into(page, "y from", "3000")
        type_into(page, "y to", "3000000")
        type_into(page, "x cells", "12")
        type_into(page, "y cells", "10")
        type_into(page, "seconds per cell", "1.5")
        wait_until(lambda: (tab.low_numbers["x"].value, tab.high_numbers["y"].value,
                            tab.count_numbers["x"].value, tab.count_numbers["y"].value,
                            tab.duration_number.value) == (3000, 3e6, 12, 10, 1.5), 20,
                   "the typed values on the server")
        t0 = sim.t
        page.get_by_role("button", name="compute map").click()
        wait_until(lambda: tab.result is not None, 240, "the map to be computed")
        assert sim.t > t0  # the simulation went on while the map computed
        assert sim.playing
        labels = tab.result.labels[sim.variant]
        assert labels.shape == (10, 12)
        assert {"stable", "bouncing"} <= set(labels.ravel())  # the pole's map has a border
        sizes = wait_until(lambda: page.evaluate(IMAGE_JS), 60, "the heatmap in the page")
        assert sizes[0][0] >= 200 and sizes[0][1] >= 150
        page.get_by_text("stable", exact=False).first.wait_for(state="visible")
        # pick column 3, row 2 with the sliders' arrow keys, then load it
        for label, n in (("cell column", 3), ("cell row", 2)):
            thumb = label_row(page, label).get_by_role("slider")
            thumb.focus()
            for _ in range(n):
                thumb.press("ArrowRight")
        wait_until(lambda: tab.picked() == (3, 2), 20, "the picked cell on the server")
        page.get_by_role("button", name="load cell into sliders").click()
        r = tab.preset.plant["radius"]
        want_k = tab.result.x.values[3] * r * r
        wait_until(lambda: float(np.ravel(sim.gains.K)[0]) == pytest.approx(want_k), 30,
                   "the cell's K in the servo")
        assert float(np.ravel(sim.gains.L)[0]) == pytest.approx(
            tab.result.y.values[2] * r * r)
        # the K slider in the page shows the loaded value
        k_box = visible_input(label_row(page, "K [N·m/rad]"))
        page.get_by_role("tab", name="Controller").click()
        wait_until(lambda: abs(float(k_box.input_value()) - want_k) <= 100.0, 30,
                   "the K slider in the page", on_fail=lambda: k_box.input_value())
        page.get_by_role("tab", name="Map").click()
        load = page.get_by_role("button", name="load cell into sliders")
        load.wait_for(state="visible")
        load.scroll_into_view_if_needed()
        page.screenshot(path=str(screenshot_dir() / "app-map.png"), timeout=60_000)
