"""Task-space mode in a real browser (Debian's chromium via playwright), issue 10.

The page switches the mode to "task space" and shows the task-space object's sliders; a
second client drags the hand handle 10 cm along x over viser's websocket (the messages the
page sends for a gizmo drag), and the server-side tool moves along x. The screenshot goes
to ``$PSMC_SCREENSHOT_DIR`` (default ``<tmp>/psmc-screenshots``) as ``app-task-space.png``.
"""

from __future__ import annotations

import re
import time

import numpy as np
import pytest
from browser_util import (
    FakeViserClient,
    app_tab,
    label_row,
    screenshot_dir,
    served_app,
    visible_input,
    wait_until,
)

pytestmark = pytest.mark.browser


@pytest.fixture(scope="module")
def served():
    with served_app(paused=True) as app:
        yield app


@pytest.fixture(scope="module")
def page(served):
    with app_tab(served) as pg:
        yield pg


def test_task_space_from_the_page_and_a_drag_along_x(page, served):
    sim = served.sim
    label_row(page, "mode").wait_for(state="visible")
    visible_input(label_row(page, "mode")).click()
    page.get_by_role("option", name=re.compile("task space")).click()
    wait_until(lambda: sim.mode == "task_space", 60, "the task-space mode on the server")
    for name in ("m_t", "b_t", "m_r", "b_r"):  # the object's sliders are shown
        label_row(page, name).wait_for(state="visible", timeout=30_000)
    sim.reset()
    home = served.home_world()
    x0 = np.array(sim.snapshot()["lanes"][0]["tool"])
    d = np.array([0.1, 0.0, 0.0])
    with FakeViserClient(served.server.get_port()) as tab:
        tab.drag("/hand", [home + d / 2, home + d], end=False)
        wait_until(lambda: sim.hand_displacement is not None
                   and np.allclose(sim.hand_displacement, d, atol=1e-9), 20, "the hand target")
        sim.play()
        path = []

        def arrived():
            path.append(np.array(sim.snapshot()["lanes"][0]["tool"]) - x0)
            return sim.t > 8.0  # the default light grip (issue 8): time constant ~2.6 s

        wait_until(arrived, 240, "8 s of simulated time", interval=0.02)
        sim.pause()
        path = np.array(path)
        travel = path[-1, 0]
        lateral = np.max(np.linalg.norm(path[:, 1:], axis=1))
        assert travel == pytest.approx(0.1, abs=0.01)
        assert lateral <= 0.1 * travel
        time.sleep(2.0)  # let the page draw the arm and its ghost where they are
        page.screenshot(path=str(screenshot_dir() / "app-task-space.png"), timeout=60_000)
