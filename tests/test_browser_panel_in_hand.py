"""The panel in a user's hands (issue 17), in Debian chromium, the page's console errors and
page errors collected: any of them fails the test.

* Number entry: typed key by key into K's box, only the final value reaches the servo;
  ``1e5`` works; a refused value (outside the panel's range) and text that is not a number
  put the previous value back and say so.
* Plots: after a release, τ settles to a value held by friction; its plot keeps drawing
  for 30 s of simulated time with a y range of at least the minimum span.
* Compare mode: the hand gizmo is at least 40 px long on screen (it was ~20).
"""

from __future__ import annotations

import io
import time

import numpy as np
import pytest
from browser_util import (
    VIEWPORT,
    canvas_screenshot,
    label_row,
    screenshot_dir,
    served_app,
    visible_input,
    wait_until,
)

from app.server.plot_range import MIN_SPAN

K_LABEL = "K [N·m/rad]"


@pytest.fixture(scope="module")
def served():
    with served_app() as app:
        app.sim.pause()
        yield app


@pytest.fixture
def page(browser, served):
    """A tab on the app; console errors and page errors fail the test at teardown."""
    context = browser.new_context(viewport=VIEWPORT)
    pg = context.new_page()
    pg.set_default_timeout(60_000)
    errors: list[str] = []
    pg.on("console", lambda m: errors.append(f"console: {m.text}") if m.type == "error" else None)
    pg.on("pageerror", lambda e: errors.append(f"page error: {e}"))
    pg.goto(f"http://127.0.0.1:{served.server.get_port()}/")
    label_row(pg, K_LABEL).wait_for(state="visible")
    yield pg
    context.close()
    assert not errors, errors


@pytest.fixture
def applied(served):
    """Every K the panel hands the simulation (both setters the K slider uses), in order."""
    sim = served.sim
    seen: list[float] = []
    originals = {n: getattr(sim, n) for n in ("set_gains", "rescale_gains")}

    def spy(name):
        def wrapper(*args, **values):
            if "K" in values:
                seen.append(float(values["K"]))
            return originals[name](*args, **values)
        return wrapper

    for n in originals:
        setattr(sim, n, spy(n))
    yield seen
    for n in originals:
        delattr(sim, n)  # the instance attribute goes, the method shows through again


def k_shown(served) -> float:
    return float(np.max(served.sim.gains.K))


def type_keys(page, box, text: str) -> None:
    box.click()
    box.press("Control+a")
    page.keyboard.type(text, delay=60)  # key by key, as a person types


def test_typing_applies_only_the_final_value_and_scientific_notation_works(page, served,
                                                                           applied):
    box = visible_input(label_row(page, K_LABEL))
    assert k_shown(served) != 120000.0
    type_keys(page, box, "120000")
    time.sleep(1.0)  # what per-keystroke sending would have sent by now is on the server
    assert applied == []
    assert box.input_value() == "120000"
    assert box.evaluate("e => e.scrollWidth <= e.clientWidth")  # six digits fit the box
    page.keyboard.press("Enter")
    wait_until(lambda: applied, 20, "the value on Enter")
    assert applied == [120000.0]
    assert k_shown(served) == 120000.0
    # scientific notation, committed by leaving the box
    type_keys(page, box, "2.5e4")
    assert box.input_value() == "2.5e4"  # the "e" is kept while typing
    page.keyboard.press("Tab")
    wait_until(lambda: len(applied) == 2, 20, "the value on blur")
    assert applied == [120000.0, 25000.0]
    type_keys(page, box, "1e5")
    page.keyboard.press("Enter")
    wait_until(lambda: len(applied) == 3, 20, "1e5")
    assert applied[-1] == 100000.0 and k_shown(served) == 100000.0
    wait_until(lambda: box.input_value() == "100000", 20, "the box showing 100000")


def test_a_refused_value_restores_the_previous_one_and_says_so(page, served, applied):
    box = visible_input(label_row(page, K_LABEL))
    type_keys(page, box, "40000")
    page.keyboard.press("Enter")
    wait_until(lambda: k_shown(served) == 40000.0, 20, "K = 40000")
    served.messages.clear()
    type_keys(page, box, "500000")  # above the panel's range
    page.keyboard.press("Enter")
    wait_until(lambda: any(t == "Refused" for t, _ in served.messages), 20, "the refusal")
    body = next(b for t, b in served.messages if t == "Refused")
    assert "500000" in body and "stays 40000" in body
    assert k_shown(served) == 40000.0
    wait_until(lambda: box.input_value() == "40000", 20, "the previous value in the box",
               on_fail=lambda: box.input_value())
    page.get_by_text("not applied", exact=False).first.wait_for(state="visible")
    assert applied == [40000.0]  # the refused value never reached the simulation
    served.messages.clear()
    type_keys(page, box, "1e30")  # used to become 130, the "e" dropped, with no message
    page.keyboard.press("Enter")
    wait_until(lambda: any(t == "Refused" for t, _ in served.messages), 20, "1e30 refused")
    assert "1e+30" in next(b for t, b in served.messages if t == "Refused")
    wait_until(lambda: box.input_value() == "40000", 20, "the previous value in the box",
               on_fail=lambda: box.input_value())
    assert applied == [40000.0] and k_shown(served) == 40000.0
    # text that is no number: the box puts the value back and says so; nothing is sent
    n = len(applied)
    type_keys(page, box, "12x")
    page.keyboard.press("Enter")
    page.locator(".psmc-entry-note").filter(has_text="not a number").wait_for(state="visible")
    assert box.input_value() == "40000"
    time.sleep(0.5)
    assert len(applied) == n and k_shown(served) == 40000.0
    page.screenshot(path=str(screenshot_dir() / "app-refused-entry.png"))


PLOT_JS = """() => Object.values(window.__viserTestpoints?.uplots || {}).map(u => {
  const d = u.chart.data; const key = '__psmcSeen';
  const fresh = u.chart[key] !== d; u.chart[key] = d;
  return {title: u.chart.root.querySelector('.u-title')?.textContent || '',
          min: u.chart.scales.y.min, max: u.chart.scales.y.max,
          last: d[1][d[1].length - 1], fresh}; })"""


def test_a_settled_tau_keeps_drawing_for_30_s(page, served):
    sim = served.sim
    served.sim.revert_to_preset()
    sim.reset()
    sim.play()
    try:
        sim.hand_displacement = (0.0, 0.08, 0.0)  # a drag, then the release
        t0 = sim.t
        wait_until(lambda: sim.t > t0 + 2.0, 60, "2 s of drag")
        sim.hand_displacement = None
        t1 = sim.t
        wait_until(lambda: sim.t > t1 + 6.0, 60, "the arm to settle")
        fresh = 0
        t2 = sim.t
        while sim.t < t2 + 30.0:
            time.sleep(2.0)
            plots = {p["title"]: p for p in page.evaluate(PLOT_JS)}
            tau = next(p for title, p in plots.items() if title.startswith("τ"))
            assert tau["max"] - tau["min"] >= MIN_SPAN["tau"] - 1e-9, tau
            fresh += bool(tau["fresh"])
        # the chart's data were replaced between (nearly) every look: it kept drawing
        assert fresh >= 8
        # and it draws what the servo outputs now (joint 1, the lane's τ)
        now = float(sim.snapshot()["lanes"][0]["tau"][0])
        wait_until(lambda: abs(next(p for p in page.evaluate(PLOT_JS)
                                    if p["title"].startswith("τ"))["last"] - now) < 0.05,
                   20, "the plot's last τ")
        page.get_by_text("friction being held", exact=False).first.wait_for(state="visible")
        page.screenshot(path=str(screenshot_dir() / "app-settled-plots.png"))
        # a tab opened while paused draws every plot's x axis (with a top padding on the
        # charts it did not: uPlot never computed the x ticks until the data changed)
        sim.pause()
        late = page.context.new_page()
        late_errors: list[str] = []
        late.on("pageerror", lambda e: late_errors.append(f"page error: {e}"))
        late.on("console", lambda m: late_errors.append(m.text) if m.type == "error" else None)
        late.goto(page.url)
        label_row(late, K_LABEL).wait_for(state="visible")
        ticks = wait_until(lambda: (v := late.evaluate(X_TICKS_JS)) and len(v) == 3
                           and all(v) and v, 30, "three plots with x ticks",
                           on_fail=lambda: str(late.evaluate(X_TICKS_JS)))
        assert all(t[0] == "-5" and t[-1] == "0" for t in ticks), ticks
        late.screenshot(path=str(screenshot_dir() / "app-plots-late-tab.png"))
        late.close()
        assert not late_errors, late_errors
    finally:
        sim.pause()


X_TICKS_JS = """() => Object.values(window.__viserTestpoints?.uplots || {})
  .map(u => u.chart.axes[0]._values)"""


def _red_extent(png: bytes) -> int:
    """Longest side [px] of the box around the gizmo's x arrow and its plane (its red)."""
    from PIL import Image

    a = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)
    mask = np.abs(a - np.array([255, 32, 96])).sum(-1) < 40
    ys, xs = np.nonzero(mask)
    if xs.size == 0:
        return 0
    return int(max(xs.max() - xs.min(), ys.max() - ys.min()))


def test_the_compare_mode_gizmo_is_a_grabbable_size(page, served):
    sim = served.sim
    sim.pause()
    sim.set_compare(True)
    served.sync_panel()
    try:
        wait_until(lambda: len(sim.lanes) == 3, 60, "three lanes")
        served._place_camera()  # the camera pulls back for three arms
        time.sleep(3.0)

        def extent():
            png = canvas_screenshot(page)
            return _red_extent(png) if _red_extent(png) >= 40 else None

        got = wait_until(extent, 60, "a gizmo at least 40 px long",
                         on_fail=lambda: f"{_red_extent(canvas_screenshot(page))} px")
        assert got >= 40
        page.screenshot(path=str(screenshot_dir() / "app-compare-gizmo.png"))
    finally:
        sim.set_compare(False)
        served.sync_panel()
