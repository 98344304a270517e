"""The product's main gesture in a real browser: drag the hand gizmo, feel it, let go.

Debian's chromium (software WebGL) through playwright, on ``serve(..., rerun="off")`` in
process so the test can read the simulation. The x arrow of the gizmo is found on screen
without hard-coded pixels: the handle's world position and its x axis are projected through
the camera that the page itself reports to the server (viser's ``client.camera``: pose,
vertical field of view, canvas size), and the press lands on the arrow's own colour nearest
to that projection in a screenshot. Then: mouse down, move along the arrow, the server sees
the hand (target and force) and the page's τ / f readout changes; mouse up, the hand is
released and the arm comes to rest. Screenshots during and after the drag go to
``$PSMC_SCREENSHOT_DIR`` (``drag-during.png``, ``drag-after.png``).
"""

from __future__ import annotations

import io

import numpy as np
import pytest
from browser_util import app_tab, canvas_screenshot, screenshot_dir, wait_until

pytestmark = pytest.mark.browser

#: drei's PivotControls (viser's transform controls) draw the x axis in #ff2060.
X_ARROW_RGB = np.array([255, 32, 96])
#: Largest distance [px] from the projected arrow at which its colour is accepted.
SEARCH_PX = 25

CANVAS_RECT_JS = """() => { let best = null, area = 0;
  for (const c of document.querySelectorAll('canvas')) {
    if (c.width * c.height > area) { area = c.width * c.height; best = c; } }
  const r = best.getBoundingClientRect();
  return [r.left, r.top, r.width, r.height]; }"""


def project(camera, points: np.ndarray) -> np.ndarray:
    """World points (n, 3) to canvas pixels (n, 2) through a viser client's camera
    (OpenCV convention: +z forward, +y down; ``fov`` is the vertical field of view)."""
    from scipy.spatial.transform import Rotation

    w, x, y, z = camera.wxyz
    R = Rotation.from_quat([x, y, z, w]).as_matrix()  # camera -> world
    pc = (np.asarray(points, float) - camera.position) @ R  # = Rᵀ (p − t), row-wise
    assert np.all(pc[:, 2] > 0), "point behind the camera"
    W, H = camera.image_width, camera.image_height
    f = 0.5 * H / np.tan(0.5 * camera.fov)
    return np.stack([0.5 * W + f * pc[:, 0] / pc[:, 2], 0.5 * H + f * pc[:, 1] / pc[:, 2]], 1)


def arrow_pixels(png: bytes) -> np.ndarray:
    """(row, col) of every pixel within 40 grey levels of the x arrow's colour."""
    from PIL import Image

    img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=float)
    d = np.abs(img - X_ARROW_RGB).max(axis=2)
    return np.argwhere(d < 40)


@pytest.fixture(scope="module")
def page(served):
    with app_tab(served) as pg:
        yield pg


def readout_text(page) -> str:
    return page.locator("table").filter(has_text="saturated").first.inner_text(timeout=60_000)


def test_drag_the_gizmo_arrow_feel_the_hand_release_and_the_arm_settles(page, served):
    sim, app = served.sim, served
    wait_until(lambda: served.server.get_clients(), 60, "the tab to connect")
    (client,) = served.server.get_clients().values()
    wait_until(lambda: client.camera.image_width > 0, 60, "the tab's camera")
    # the arm is drawn and at rest at home, the hand released
    wait_until(lambda: len(arrow_pixels(canvas_screenshot(page))) > 20, 120,
               "the gizmo to be drawn")
    assert sim.playing and sim.hand_displacement is None
    home = app.home_world()
    home_tool0 = sim.lanes[0].home_tool.copy()
    np.testing.assert_allclose(app.handle.position, home, atol=1e-3)
    before = readout_text(page)

    # where the x arrow is: projected, then its own colour nearest to the projection
    cam = client.camera
    scale = 0.15  # app.handle's scale (world units: the arrow is about this long)
    along = home + np.outer(np.linspace(0.25, 0.9, 14), [scale, 0.0, 0.0])
    proj = project(cam, along)
    left, top, width, height = page.evaluate(CANVAS_RECT_JS)
    to_page = width / cam.image_width  # canvas pixels -> CSS pixels

    def arrow_near(points) -> np.ndarray:
        """x-arrow pixels of a fresh screenshot within SEARCH_PX of ``points`` (canvas px)."""
        px = arrow_pixels(canvas_screenshot(page))[:, ::-1] + 0.5  # (x, y), page pixels
        canvas_px = (px - [left, top]) / to_page
        dist = np.min(np.linalg.norm(canvas_px[:, None, :] - points[None], axis=2), axis=1)
        return canvas_px[dist < SEARCH_PX]

    near = arrow_near(proj)
    assert len(near) > 5, f"no x-arrow pixels near the projection {proj[[0, -1]].round()}"
    mid = proj[len(proj) // 2]
    grab = near[np.argmin(np.linalg.norm(near - mid, axis=1))]
    start = np.array([left, top]) + grab * to_page
    direction = proj[-1] - proj[0]
    direction /= np.linalg.norm(direction)

    # press on the arrow and drag it 15 cm outward along its own screen direction (the
    # pixels per metre along the arrow from the same projection)
    pull = 0.15
    px_per_m = np.linalg.norm(np.subtract(*project(cam, [home + [pull, 0.0, 0.0], home]))) / pull

    def felt() -> float:  # the largest joint torque the hand produced in the last second
        (lane_history,) = sim.history(1.0, ("f",)).values()
        return float(np.abs(lane_history["f"]).max(initial=0.0))

    page.mouse.move(*start)
    page.mouse.down()
    hand_forces, joint_torques = [], []
    for i in range(1, 9):
        page.mouse.move(*(start + direction * to_page * px_per_m * pull * i / 8), steps=2)
        hand_forces.append(float(np.linalg.norm(sim.snapshot()["lanes"][0]["f_hand"])))
        joint_torques.append(felt())
    wait_until(lambda: sim.hand_displacement is not None
               and sim.hand_displacement[0] > 0.5 * pull, 60, "the server to see the hand move +x",
               on_fail=lambda: f"hand displacement {sim.hand_displacement}")
    d = sim.hand_displacement
    assert d[0] == pytest.approx(pull, abs=0.5 * pull), d  # where the pointer took the arrow
    assert abs(d[1]) < 0.1 * d[0] and abs(d[2]) < 0.1 * d[0]  # the x arrow moves along x
    # the server felt the hand while the pointer pulled: its force on the tool, Jᵀf read.
    # (Small: the pointer moves slowly in software WebGL and the light grip's tool keeps up
    # within millimetres; released, both are exactly 0.)
    assert max(hand_forces) > 0.01 and max(joint_torques) > 0.05, (hand_forces, joint_torques)
    wait_until(lambda: readout_text(page) != before, 60, "the page's readout to change")
    moved = project(cam, home + d + np.outer(np.linspace(0.25, 0.9, 14), [scale, 0.0, 0.0]))
    wait_until(lambda: len(arrow_near(moved)) > 5, 60, "the page to draw the gizmo moved")
    wait_until(lambda: np.linalg.norm(sim.snapshot()["lanes"][0]["tool"] - home_tool0) > 0.05,
               60, "the tool to follow the hand")
    page.screenshot(path=str(screenshot_dir() / "drag-during.png"), timeout=60_000)
    x_held = sim.snapshot()["lanes"][0]["tool"].copy()
    page.mouse.up()

    wait_until(lambda: sim.hand_displacement is None, 60, "the release")
    home_tool = sim.lanes[0].home_tool

    def settled():
        lane = sim.snapshot()["lanes"][0]
        sl = sim.lanes[0]
        return (lane["hand_target"] is None and not lane["saturated"].any()
                and np.abs(sl.plant.v).max() < 0.01
                and np.abs(sl.lane.admittance.p_d - lane["q"]).max() < 0.02)

    wait_until(settled, 120, "the arm to come to rest after the release",
               on_fail=lambda: f"t = {sim.t:.1f} s, v = {np.abs(sim.lanes[0].plant.v).max():.3f}")
    t_rest = sim.t
    wait_until(lambda: sim.t > t_rest + 1.0, 60, "a second of simulation after rest")
    assert sim.hand_displacement is None  # nothing grabbed the arm again
    lane = sim.snapshot()["lanes"][0]
    assert np.all(np.isfinite(lane["q"])) and not lane["diverged"]
    assert np.all(lane["f_hand"] == 0.0)  # the hand is gone
    assert lane["tool"][0] > home_tool[0] + 0.01  # it stays where the hand left it
    assert np.linalg.norm(lane["tool"] - x_held) < 0.2
    page.screenshot(path=str(screenshot_dir() / "drag-after.png"), timeout=60_000)
