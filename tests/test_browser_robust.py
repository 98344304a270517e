"""The Robust tab in a real browser (Debian's chromium via playwright): open the tab, press
*check robustness*, see the fraction stable, tune a few trials and load the tuned gains
into the sliders while the simulation keeps running. A screenshot is saved
(``$PSMC_SCREENSHOT_DIR``, default ``<tmp>/psmc-screenshots/app-robust.png``)."""

from __future__ import annotations

import numpy as np
import pytest
from browser_util import app_tab, screenshot_dir, served_app, type_into, wait_until

pytestmark = pytest.mark.browser


def test_robust_tab_checks_tunes_and_loads(tmp_path):
    with served_app(preset="exp1-rubber") as served:
        tab, sim = served.robust_tab, served.sim
        with app_tab(served) as page:
            page.get_by_role("tab", name="Robust").click()
            type_into(page, "samples", "20")
            type_into(page, "tune trials", "3")
            wait_until(lambda: (tab.samples_number.value, tab.budget_number.value) == (20, 3),
                       20, "the typed values on the server")
            t0 = sim.t
            page.get_by_role("button", name="check robustness").click()
            wait_until(lambda: tab.result is not None and not tab.busy, 240, "the check")
            assert sim.t > t0 and sim.playing
            page.get_by_text("% stable", exact=False).first.wait_for(state="visible")
            before = float(np.ravel(sim.gains.K)[0])
            page.get_by_role("button", name="tune").click()
            wait_until(lambda: tab.tuned is not None and not tab.busy, 300, "the tuner")
            load = page.get_by_role("button", name="load tuned gains")
            load.wait_for(state="visible")
            load.click()
            r = tab._preset().plant["radius"]
            want = tab.tuned["best"]["gains"]["K"] * r * r
            wait_until(lambda: float(np.ravel(sim.gains.K)[0]) == pytest.approx(want), 30,
                       "the tuned K in the servo")
            assert want != pytest.approx(before) or tab.tuned["best"]["number"] == 0
            page.get_by_text("held-out", exact=False).first.wait_for(state="visible")
            page.screenshot(path=str(screenshot_dir() / "app-robust.png"), timeout=60_000)
