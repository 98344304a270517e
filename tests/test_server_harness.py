"""The test harness itself, against a bare viser server: ``FakeViserClient`` is seen as a
browser tab (a test helper that could not fail would make every app test meaningless)."""

from __future__ import annotations

import numpy as np
import pytest
import viser
from browser_util import FakeViserClient, free_port, port_answers, wait_until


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

    async def on_gizmo(e):  # a coroutine, as the app's: viser awaits it in message order
        phases.append((e.phase, tuple(np.round(e.target.position, 6))))

    gizmo.on_update(on_gizmo)
    server.on_client_connect(lambda c: connected.append(c.client_id))
    server.on_client_disconnect(lambda c: disconnected.append(c.client_id))

    client = FakeViserClient(port)
    wait_until(lambda: connected, 20, "the fake client to count as connected")
    client.set_gui(slider._impl.uuid, 7.0)
    wait_until(lambda: seen_values == [7.0], 20, "the slider callback")
    assert slider.value == 7.0
    client.drag("/hand", [(0.1, 0.0, 0.0), (0.2, -0.1, 0.3)], end=False)
    wait_until(lambda: len(phases) == 3, 20, "start + 2 updates")
    assert [p for p, _ in phases] == ["start", "update", "update"]
    assert [pos for _, pos in phases[1:]] == [(0.1, 0.0, 0.0), (0.2, -0.1, 0.3)]
    np.testing.assert_allclose(gizmo.position, (0.2, -0.1, 0.3))
    assert client.received_frames > 0  # the server streamed the scene to it
    # server -> client: notifications and file downloads are decoded
    uploads: list[tuple[str, bytes]] = []
    button = server.gui.add_upload_button("import")
    button.on_upload(lambda e: uploads.append((e.target.value.name, e.target.value.content)))
    text = ("x = 1\n" * 2000).encode()  # several parts
    client.upload(button._impl.uuid, "p.toml", text)
    wait_until(lambda: uploads, 20, "the upload callback")
    assert uploads == [("p.toml", text)]
    server.get_clients()[connected[0]].add_notification("Refused", "K = -1 is out of range")
    server.get_clients()[connected[0]].send_file_download("a.toml", text)
    wait_until(lambda: client.notifications() == [("Refused", "K = -1 is out of range")], 20,
               "the notification to reach the client")
    wait_until(lambda: client.downloads().get("a.toml") == text, 20, "the download")
    client.close()  # mid-drag, like closing the tab while dragging
    wait_until(lambda: disconnected == connected, 20, "the disconnect callback")
    wait_until(lambda: phases[-1][0] == "end", 20, "viser's synthesized drag end")
