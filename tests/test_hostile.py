"""A server that trusts no client (issue 18): hostile websocket clients against a served app,
the guard's value checks and its except path, stalled clients, the access token, uploads.

The app is served in process (``serve(..., rerun="off", block=False)``, the code path of
``psmc-tuner serve --rerun off``); the clients speak viser's websocket protocol
(:class:`browser_util.FakeViserClient`, raw sockets for the client that never reads).
"""

from __future__ import annotations

import base64
import functools
import math
import os
import socket
import time

import numpy as np
import pytest
from browser_util import FakeViserClient, free_port, wait_until
from hostile_probes import SilentTab, run_probes

from app.io.presets import load_preset, preset_to_toml
from app.server.guard import (
    MAX_UPLOADS,
    NUMBER_BOUNDS,
    STALL_BYTES,
    STALL_SECONDS,
    ClientGuard,
    Refused,
    check_value,
    guard_callback,
)
from app.server.panel import PanelMixin


@pytest.fixture(scope="module")
def app(served):
    return served  # the default served app (tests/conftest.py)


def _settle(app, timeout=10.0):
    wait_until(lambda: not app.server.get_clients(), timeout, "the previous tabs to close")


# ----------------------------------------------------------------- the hostile suite
def test_hostile_clients_change_nothing_and_every_refusal_is_shown(app):
    """Every bad value to every widget, paths and /dev/zero to *load preset*, ×1e300 /
    ×1e6 / ×10 scales, the nested / q0 / dt / oversized / lying uploads, NaN drags, a tab
    without its camera message, a share-tunnel request: the server stays up, the watching
    tabs stay connected and are never sent a bad value, every widget keeps its value and
    the sender is sent it back, the gains do not change, no file outside presets/ is
    opened, no traceback, the simulation keeps running."""
    out = run_probes(app)
    said = out.line() + f"; changed {out.widgets_changed}; not restored {out.not_restored}"
    assert out.messages > 300, said
    assert out.tracebacks == 0, said
    assert out.tabs_dropped == 0, said
    assert out.bad_values_pushed == 0, said
    assert out.widgets_changed == [], said
    assert out.not_restored == [], said
    assert out.files_opened == [], said
    assert out.gains_finite and not out.gains_changed and out.gains_beyond_sliders == [], said
    assert out.t_advanced, said
    assert out.notices >= 0.8 * out.messages, said  # one per refused message (a few silent)
    _settle(app)


def test_a_good_upload_and_a_good_value_still_work(app):
    """The gate refuses only what is bad: a valid slider value and a valid preset upload
    from a tab go through as before."""
    with FakeViserClient(app.server.get_port()) as tab:
        wait_until(lambda: app.server.get_clients(), 20, "the tab to connect")
        app.joint_dropdown.value = "all joints"
        tab.set_gui(app.sliders["H"]._impl.uuid, 0.25)
        wait_until(lambda: math.isclose(float(np.max(app.sim.gains.H)), 0.25), 20,
                   "H applied")
        text = preset_to_toml(load_preset("exp4")).encode()
        tab.upload(app.import_button._impl.uuid, "exp4.toml", text, chunk=512 * 1024)
        wait_until(lambda: any(t == "Imported" for t, _ in tab.notifications()), 60,
                   "the upload imported")
        assert app.sim.preset.name == load_preset("exp4").name
    _settle(app)


def test_an_int_beyond_64_bits_disconnects_nobody(app):
    """'x cells' = 2.0**64 alone (before: stored as the int 2**64, whose re-send broke the
    serialisation of every other tab and of every new one, closed with 1011)."""
    cells = app.map_tab.count_numbers["x"]
    old = cells.value
    with FakeViserClient(app.server.get_port()) as watcher, \
            FakeViserClient(app.server.get_port()) as attacker:
        wait_until(lambda: len(app.server.get_clients()) >= 2, 20, "two tabs")
        attacker.set_gui(cells._impl.uuid, float(2**64))
        time.sleep(1.0)
        with FakeViserClient(app.server.get_port()) as late:
            time.sleep(1.5)
            assert not late.closed and late.received_frames > 0
        assert not watcher.closed and not attacker.closed
        assert cells.value == old
        assert attacker.gui_values(cells._impl.uuid)[-1] == old
    _settle(app)


def test_one_refusal_is_one_notice_and_one_short_log_line(app, caplog):
    """A 1 MB text is refused with one notice to its sender and one log line of at most
    200 characters (the value is not echoed whole)."""
    import logging

    text = app.fd_switch_text
    old = text.value
    with FakeViserClient(app.server.get_port()) as tab:
        wait_until(lambda: app.server.get_clients(), 20, "the tab to connect")
        with caplog.at_level(logging.INFO, logger="app.server.guard"):
            tab.set_gui(text._impl.uuid, "-8, " * 250_000)
            wait_until(lambda: tab.notifications(), 10, "the notice")
            time.sleep(0.5)
        records = [r for r in caplog.records if r.name == "app.server.guard"]
        assert len(records) == 1 and len(records[0].getMessage()) <= 200
        assert len(tab.notifications()) == 1
        assert tab.notifications()[0][0] == "Refused"
        assert "at most 256" in tab.notifications()[0][1]
        assert text.value == old
    _settle(app)


def test_a_tab_may_not_pile_up_abandoned_uploads(app):
    """Uploads started and never finished: the third is refused (at most MAX_UPLOADS under
    way per tab, so at most 2 MiB buffered); closing the tab frees them."""
    import uuid as uuid_mod

    from viser import _messages as m

    button = app.import_button._impl.uuid
    with FakeViserClient(app.server.get_port()) as tab:
        wait_until(lambda: app.server.get_clients(), 20, "the tab to connect")
        for i in range(MAX_UPLOADS + 1):
            tid = str(uuid_mod.uuid4())
            tab.send(m.FileTransferStartUpload(source_component_uuid=button, transfer_uuid=tid,
                                               filename=f"a{i}.toml", mime_type="text/plain",
                                               part_count=2, size_bytes=1000))
            tab.send(m.FileTransferPart(source_component_uuid=button, transfer_uuid=tid,
                                        part_index=0, content=b"#" * 500))
        wait_until(lambda: any("under way" in b for _, b in tab.notifications()), 10,
                   "the third refused")
        assert len(tab.notifications()) == 1
        assert len(app.guard._uploads) == MAX_UPLOADS
    wait_until(lambda: not app.guard._uploads, 10, "the tab's uploads forgotten")
    assert not app.server.gui._current_file_upload_states
    _settle(app)


def test_a_camera_less_tab_changes_nothing(app):
    """viser runs no callback for a websocket that never sent its camera message, but it
    stored and re-sent the value (every tab showed K = 12345): now it is not stored."""
    from viser import _messages as m

    k = app.sliders["K"].value
    with FakeViserClient(app.server.get_port()) as watcher, \
            SilentTab(app.server.get_port()) as silent:
        wait_until(lambda: app.server.get_clients(), 20, "the watcher to connect")
        silent.send(m.GuiUpdateMessage(uuid=app.sliders["K"]._impl.uuid,
                                       updates={"value": 12345.0}))
        time.sleep(1.0)
        assert app.sliders["K"].value == k
        assert 12345.0 not in watcher.gui_values(app.sliders["K"]._impl.uuid)
    _settle(app)


# ----------------------------------------------------------------- stalled clients
def _raw_tab(port: int) -> socket.socket:
    """A websocket that completes the handshake, sends its camera message and then never
    reads (a tiny receive buffer, so the server's send buffer fills at once)."""
    import msgspec.msgpack
    import viser
    from viser import _messages as m

    s = socket.socket()
    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    s.connect(("127.0.0.1", port))
    key = base64.b64encode(os.urandom(16)).decode()
    s.sendall((f"GET / HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\n"
               f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\n"
               f"Sec-WebSocket-Version: 13\r\nSec-WebSocket-Protocol: viser-v{viser.__version__}"
               "\r\n\r\n").encode())
    head = b""
    while b"\r\n\r\n" not in head:
        head += s.recv(1)
    assert b" 101 " in head.split(b"\r\n")[0], head
    payload = msgspec.msgpack.encode(m.ViewerCameraMessage(
        wxyz=(1.0, 0.0, 0.0, 0.0), position=(1.5, -1.5, 1.2), fov=1.0, near=0.01, far=100.0,
        image_height=800, image_width=1280, look_at=(0.0, 0.0, 0.4),
        up_direction=(0.0, 0.0, 1.0)).as_serializable_dict())
    mask = os.urandom(4)
    n = len(payload)
    header = bytes([0x82]) + (bytes([0x80 | n]) if n < 126 else
                              bytes([0x80 | 126]) + n.to_bytes(2, "big"))
    s.sendall(header + mask + bytes(b ^ mask[i % 4] for i, b in enumerate(payload)))
    return s


def test_a_client_that_never_reads_is_dropped_and_the_others_go_on(app):
    """A connection whose send buffer stays full for the stall time is aborted; a tab
    that reads keeps receiving the whole time and stays connected."""
    app.guard.stall_seconds = 2.0
    try:
        with FakeViserClient(app.server.get_port()) as reader:
            stuck = _raw_tab(app.server.get_port())
            try:
                wait_until(lambda: len(app.server.get_clients()) >= 2, 20, "both connected")
                ws = app.server._websock_server
                before = set(ws._live_connections)
                # the stuck one's buffer grows past the threshold (the scene streams at 30 Hz)
                wait_until(lambda: any(c.transport.get_write_buffer_size() > STALL_BYTES
                                       for c in list(ws._live_connections.values())), 30,
                           "the stuck client's send buffer to fill")
                frames = reader.received_frames
                wait_until(lambda: app.guard.dropped, 20, "the stuck client to be dropped")
                dropped = app.guard.dropped[-1]
                assert dropped in before
                wait_until(lambda: dropped not in ws._live_connections, 10, "it is gone")
                assert not reader.closed
                time.sleep(0.5)
                assert reader.received_frames > frames  # the reader was never held up
                assert len(app.server.get_clients()) == 1
            finally:
                stuck.close()
    finally:
        app.guard.stall_seconds = STALL_SECONDS
    _settle(app)


# ----------------------------------------------------------------- the token
def test_a_tab_without_the_token_only_watches(app):
    """With a token, a tab's edits are refused (value restored, notice) until it enters
    the token in its own field and presses unlock; a wrong token is refused; then its
    edits apply."""
    from viser import _messages as m

    app.guard.token = "s3cret-token-for-test"
    try:
        with FakeViserClient(app.server.get_port()) as tab:
            wait_until(lambda: app.server.get_clients(), 20, "the tab to connect")
            client = next(iter(app.server.get_clients().values()))
            wait_until(lambda: len(client.gui._gui_input_handle_from_uuid) == 2, 10,
                       "its token field and unlock button")
            own = {h.label: u for u, h in client.gui._gui_input_handle_from_uuid.items()}
            field_uuid, unlock_uuid = own["access token"], own["unlock"]
            h_uuid = app.sliders["H"]._impl.uuid
            old = app.sliders["H"].value
            new = 0.3 if old != 0.3 else 0.35
            tab.set_gui(h_uuid, new)
            wait_until(lambda: any("access token" in b for _, b in tab.notifications()), 10,
                       "the refusal")
            assert app.sliders["H"].value == old
            tab.send(m.GuiUpdateMessage(uuid=field_uuid, updates={"value": "wrong-token!"}))
            tab.click(unlock_uuid)
            wait_until(lambda: any(b == "wrong access token" for _, b in tab.notifications()),
                       10, "the wrong token refused")
            assert client.client_id not in app.guard.authorized
            tab.send(m.GuiUpdateMessage(uuid=field_uuid,
                                        updates={"value": "s3cret-token-for-test"}))
            time.sleep(0.3)  # typing alone unlocks nothing
            assert client.client_id not in app.guard.authorized
            tab.click(unlock_uuid)
            wait_until(lambda: client.client_id in app.guard.authorized, 10, "unlocked")
            tab.set_gui(h_uuid, new)
            wait_until(lambda: math.isclose(app.sliders["H"].value, new), 10, "H applied")
    finally:
        app.guard.token = None
        app.guard.authorized.clear()
    _settle(app)


# ----------------------------------------------------------------- the callbacks' guard
class _Recorder:
    def __init__(self, fail_notify=False, fail_sync=False):
        self._syncing = False
        self.notices, self.syncs = [], 0
        self.fail_notify, self.fail_sync = fail_notify, fail_sync

    def notify(self, title, body, client=None, color=None, auto_close=6.0):
        self.notices.append((title, body))
        if self.fail_notify:
            raise RuntimeError("notify broke")

    def sync_panel(self):
        self.syncs += 1
        if self.fail_sync:
            raise RuntimeError("sync broke")


def _boom(kind, i, event):
    raise kind(f"broken {i}")


@pytest.mark.parametrize("fail_notify,fail_sync", [(False, False), (True, False),
                                                   (False, True), (True, True)])
def test_a_broken_callback_still_shows_a_notice(fail_notify, fail_sync):
    """The except path of the callbacks' guard: a functools.partial that raises (no
    __name__: the old guard itself failed there) gives a red notice and a re-sync; a
    ValueError a yellow 'Refused'; a failing notify or re-sync does not escape."""
    rec = _Recorder(fail_notify, fail_sync)
    guard_callback(rec, functools.partial(_boom, RuntimeError, 1))(None)
    guard_callback(rec, functools.partial(_boom, ValueError, 2))(None)
    assert rec.notices == [("Error", "RuntimeError: broken 1"), ("Refused", "broken 2")]
    assert rec.syncs == 2
    rec._syncing = True  # while the panel syncs, callbacks do not run
    assert guard_callback(rec, functools.partial(_boom, RuntimeError, 3))(None) is None
    assert len(rec.notices) == 2


def test_the_drawing_loop_survives_a_failing_callback(app):
    """A handler that raises, bound through the panel's own bind, leaves the display loop
    drawing (the t readout advances) and the tab gets the notice."""
    b = app.server.gui.add_button("boom (test)")
    app.bind(b, functools.partial(_boom, KeyError, 4))
    try:
        with FakeViserClient(app.server.get_port()) as tab:
            wait_until(lambda: app.server.get_clients(), 20, "the tab to connect")
            tab.click(b._impl.uuid)
            wait_until(lambda: any(t == "Error" for t, _ in tab.notifications()), 10,
                       "the error notice")
            first = app.status.content
            wait_until(lambda: app.status.content != first, 10, "the readout to advance")
    finally:
        b.remove()
    _settle(app)


# ----------------------------------------------------------------- value checks, unit
class _H:
    """A stand-in for a viser handle: the attributes check_value reads."""

    def __init__(self, kind, value, **kw):
        self.__class__ = type(kind, (_H,), {})
        self.value, self.label = value, kw.pop("label", "w")
        for k, v in kw.items():
            setattr(self, k, v)


@pytest.mark.parametrize("kind,value,kw,sent,ok", [
    ("GuiDropdownHandle", "a", {"options": ("a", "b")}, "b", True),
    ("GuiDropdownHandle", "a", {"options": ("a", "b")}, "c", False),
    ("GuiDropdownHandle", "a", {"options": ("a", "b")}, 1, False),
    ("GuiTextHandle", "", {}, "x" * 256, True),
    ("GuiTextHandle", "", {}, "x" * 257, False),
    ("GuiSliderHandle", 1.0, {"min": 0.0, "max": 2.0}, 2.0, True),
    ("GuiSliderHandle", 1.0, {"min": 0.0, "max": 2.0}, 2.0000001, False),
    ("GuiSliderHandle", 1.0, {"min": 0.0, "max": 0.3}, 0.1 + 0.2, True),  # 0.30000000000000004
    ("GuiSliderHandle", 1.0, {"min": 0.0, "max": 2.0}, float("nan"), False),
    ("GuiSliderHandle", 1.0, {"min": 0.0, "max": 2.0}, True, False),
    ("GuiNumberHandle", 3, {"min": 2, "max": 128}, 128, True),
    ("GuiNumberHandle", 3, {"min": 2, "max": 128}, 4.0, True),
    ("GuiNumberHandle", 3, {"min": 2, "max": 128}, 4.5, False),
    ("GuiNumberHandle", 3, {"min": None, "max": None}, float(2**64), False),
    ("GuiNumberHandle", 1.0, {"min": None, "max": None}, 1e308, False),
    ("GuiNumberHandle", 1.0, {"min": None, "max": None, "label": "all joints ×"}, 100.0, True),
    ("GuiNumberHandle", 1.0, {"min": None, "max": None, "label": "all joints ×"}, 101.0, False),
    ("GuiCheckboxHandle", False, {}, True, True),
    ("GuiCheckboxHandle", False, {}, 1, False),
    ("GuiVector3Handle", (0.0, 0.0, 0.0), {"min": None, "max": None}, [1.0, 2.0, 3.0], True),
    ("GuiVector3Handle", (0.0, 0.0, 0.0), {"min": None, "max": None}, [1.0, 2.0], False),
    ("GuiVector3Handle", (0.0, 0.0, 0.0), {"min": None, "max": None}, [float("inf"), 0, 0],
     False),
    ("GuiUploadButtonHandle", None, {}, "x", False),
])
def test_check_value(kind, value, kw, sent, ok):
    h = _H(kind, value, **kw)
    if ok:
        got = check_value(h, sent)
        if isinstance(sent, float) and getattr(h, "max", None) is not None:
            sent = min(max(sent, h.min), h.max)  # within rounding: clamped into the range
        assert got == (tuple(sent) if isinstance(sent, list) else sent)
        assert type(got) is type(value) or isinstance(value, tuple)
    else:
        with pytest.raises(Refused):
            check_value(h, sent)


def test_every_number_widget_of_the_panel_has_a_range(app):
    """No number field falls back to the generic bound: each has its own min/max or an
    entry in NUMBER_BOUNDS (a new field without one fails here)."""
    for h in app.server.gui._gui_input_handle_from_uuid.values():
        if type(h).__name__ in ("GuiNumberHandle", "GuiVector3Handle", "GuiSliderHandle"):
            own = getattr(h, "min", None) is not None and getattr(h, "max", None) is not None
            assert own or h.label in NUMBER_BOUNDS, h.label


def test_a_second_guard_on_a_server_replaces_the_first():
    """Two apps on one server (the bench builds a second): one gate, not two; closing it
    gives viser its own handlers back."""
    import viser
    from viser import _messages as m

    server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    try:
        handlers = server._websock_server._incoming_handlers[m.GuiUpdateMessage]
        original = list(handlers)
        g1 = ClientGuard(_Recorder(), server)
        first = list(handlers)
        g2 = ClientGuard(_Recorder(), server)
        assert len(handlers) == len(original) == 1
        assert handlers[0] is not first[0] and handlers[0] != original[0]
        assert g1._stop.is_set() and not g2._stop.is_set()
        g2.close()
        assert handlers == original
    finally:
        server.stop()


def test_overlapping_syncs_leave_the_callbacks_live():
    """The display thread and a callback may sync the panel at once; whichever ends first,
    callbacks are skipped exactly while one of them is still syncing, and run again after
    (restoring a saved flag left them skipped for good: the hostile suite's load hit it)."""
    import threading

    p = PanelMixin.__new__(PanelMixin)
    p._syncing, p._sync_depth, p._sync_lock = False, 0, threading.Lock()
    a, b = p.syncing(), p.syncing()
    a.__enter__()
    b.__enter__()
    a.__exit__(None, None, None)
    assert p._syncing  # b is still setting widgets
    b.__exit__(None, None, None)
    assert not p._syncing  # and now callbacks run again
