"""The web app without a browser: the simulation headless, then the viser server.

Part 1 checks the harness itself against a bare viser server (a test helper that could
not fail would make every test below meaningless). Part 2 drives ``Simulation`` headless
with ``advance`` (loop semantics). Part 3 starts ``TunerApp`` on a free port, in process,
rerun off, and drives it through its GUI handles and through a websocket client that
sends what a browser tab sends (``FakeViserClient``).
"""

from __future__ import annotations

import numpy as np
import pytest
import viser

try:
    from browser_util import FakeViserClient, free_port, port_answers, wait_until
except ImportError:  # tests/ imported as a package
    from tests.browser_util import FakeViserClient, free_port, port_answers, wait_until


# =========================================================================== part 1: harness


@pytest.fixture
def bare_server():
    server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    yield server
    server.stop()


def test_harness_fake_client_is_seen_as_a_browser_tab(bare_server):
    """GUI edits, gizmo drags and a dropped connection from FakeViserClient reach the
    server's callbacks exactly as a browser's would."""
    server = bare_server
    port = server.get_port()
    assert port_answers("127.0.0.1", port)
    slider = server.gui.add_slider("K", min=0.0, max=10.0, step=1.0, initial_value=1.0)
    gizmo = server.scene.add_transform_controls("/hand", scale=0.2)
    seen_values: list[float] = []
    phases: list[tuple[str, tuple]] = []
    connected: list[int] = []
    disconnected: list[int] = []
    slider.on_update(lambda e: seen_values.append(e.target.value))
    gizmo.on_update(lambda e: phases.append((e.phase, tuple(np.round(e.target.position, 6)))))
    server.on_client_connect(lambda c: connected.append(c.client_id))
    server.on_client_disconnect(lambda c: disconnected.append(c.client_id))

    client = FakeViserClient(port)
    wait_until(lambda: connected, 10, "the fake client to count as connected")
    client.set_gui(slider._impl.uuid, 7.0)
    wait_until(lambda: seen_values == [7.0], 10, "the slider callback")
    assert slider.value == 7.0
    client.drag("/hand", [(0.1, 0.0, 0.0), (0.2, -0.1, 0.3)], end=False)
    wait_until(lambda: len(phases) == 3, 10, "start + 2 updates")
    assert [p for p, _ in phases] == ["start", "update", "update"]
    assert phases[-1][1] == (0.2, -0.1, 0.3)
    np.testing.assert_allclose(gizmo.position, (0.2, -0.1, 0.3))
    assert client.received_frames > 0  # the server streamed the scene to it
    client.close()  # mid-drag, like closing the tab while dragging
    wait_until(lambda: disconnected == connected, 10, "the disconnect callback")
    wait_until(lambda: phases[-1][0] == "end", 10, "viser's synthesized drag end")
