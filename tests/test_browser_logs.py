"""The Logs tab in a real browser (Debian's chromium via playwright): upload a bad log (the
page shows the reader's message, the simulation is unchanged), upload a good one, replay it
and see the log and the replay drawn. A screenshot is saved (``$PSMC_SCREENSHOT_DIR``,
default ``<tmp>/psmc-screenshots/app-logs.png``)."""

from __future__ import annotations

import pytest
from browser_util import app_tab, screenshot_dir, served_app, wait_until

from app.logs.csvlog import write_csv
from app.logs.record import RecordOptions, record

pytestmark = pytest.mark.browser

IMAGE_JS = """() => Array.from(document.querySelectorAll('img'))
  .filter(i => i.naturalWidth >= 200 && i.offsetParent !== null)
  .map(i => [i.naturalWidth, i.naturalHeight])"""


def test_logs_tab_refuses_a_bad_log_then_replays_a_good_one(tmp_path):
    with served_app(paused=True) as app:
        tab, sim = app.logs_tab, app.sim
        before = sim.to_preset().to_dict()
        bad = tmp_path / "bad.csv"
        bad.write_text("t,q1,tau1\n0,0,0\n0.001,0,0\n0.0005,0,0\n")
        good = write_csv(record(sim.to_preset(), RecordOptions(duration=1.0)),
                         tmp_path / "arm.csv")
        with app_tab(app) as page:
            page.get_by_role("tab", name="Logs").click()
            button = page.get_by_role("button", name="load log (CSV, MCAP, .rrd)")
            button.wait_for(state="visible")
            with page.expect_file_chooser() as fc:
                button.click()
            fc.value.set_files(str(bad))
            page.get_by_text("time is not increasing at sample 2", exact=False).first.wait_for(
                state="visible")
            assert tab.log is None and sim.to_preset().to_dict() == before
            with page.expect_file_chooser() as fc:
                button.click()
            fc.value.set_files(str(good))
            wait_until(lambda: tab.log is not None, 60, "the log on the server")
            page.get_by_role("button", name="replay").click()
            wait_until(lambda: tab.replay_result is not None, 120, "the replay")
            sizes = wait_until(lambda: page.evaluate(IMAGE_JS), 60, "the plot in the page")
            assert sizes[0][0] >= 200
            page.get_by_text("RMS(sim − log) of p", exact=False).first.wait_for(state="visible")
            page.screenshot(path=str(screenshot_dir() / "app-logs.png"), timeout=60_000)
