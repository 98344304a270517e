"""Helpers for the web-app tests (``test_app_*.py``, ``test_browser*.py``; their shared fixtures
are in ``conftest.py``).

- ``free_port`` / ``wait_for_port``: pick a free TCP port on localhost, wait until a
  server answers on it.
- ``ServerProcess``: ``python -m app serve --port P --rerun off`` as a subprocess with its
  output captured to a log file (shown when it fails to come up).
- ``FakeViserClient``: a minimal websocket client that speaks viser's wire protocol
  (msgpack, subprotocol ``viser-v<version>``), so server tests can send what a browser
  sends (camera pose, transform-control drags, GUI edits, button clicks, file uploads),
  read what the server sends a tab (notifications, file downloads, GUI value pushes),
  and then drop the connection, without a browser.
- ``launch_chromium``: Debian's chromium via playwright with the flags from docs/design.md;
  a missing binary is a test FAILURE with a clear message, never a skip.
- ``canvas_screenshot`` / ``pixel_variance``: how "the 3D canvas is not blank" is
  measured (overlays hidden, so the panel cannot pass for a drawn scene).
- ``wait_until``: poll a predicate (no timing assertions: the timeout only bounds a hang).
- ``served_app`` / ``app_tab``: the app as ``psmc-tuner serve --rerun off`` runs it, in
  process (cheap lights for software WebGL), and a chromium tab open on it.
- ``screenshot_dir``: where screenshots go (env ``PSMC_SCREENSHOT_DIR``, default a
  ``psmc-screenshots`` folder in the system temp dir).
"""

from __future__ import annotations

import io
import os
import re
import signal
import subprocess
import sys
import tempfile
import threading
import time
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Callable, Iterator, Optional

import numpy as np

from app.server.app import serve
from app.traces import viewer_process
from app.traces.viewer_process import stop_process

REPO = Path(__file__).resolve().parents[1]
CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--enable-unsafe-swiftshader",
    "--use-angle=swiftshader",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]
VIEWPORT = {"width": 1280, "height": 800}


# --------------------------------------------------------------------------- ports


#: A TCP port that was free a moment ago (bind to 0, read it back, release): the app's own.
free_port = viewer_process.free_port


#: True if something accepts TCP connections on ``host:port`` (the app's own check).
port_answers = viewer_process.port_answers


def wait_until(pred: Callable[[], Any], timeout: float, what: str, interval: float = 0.05,
               on_fail: Optional[Callable[[], str]] = None) -> Any:
    """Poll ``pred()`` until truthy and return its value; AssertionError naming ``what``.

    The timeout only bounds a hang (a broken feature); it is not a speed requirement.
    """
    deadline = time.monotonic() + timeout
    last_exc: Optional[BaseException] = None
    while True:
        try:
            value = pred()
            if value:
                return value
        except Exception as exc:  # keep polling; report the last error on timeout
            last_exc = exc
        if time.monotonic() > deadline:
            extra = f" (last error: {last_exc!r})" if last_exc is not None else ""
            if on_fail is not None:
                extra += "\n" + on_fail()
            raise AssertionError(f"timed out after {timeout:.0f} s waiting for {what}{extra}")
        time.sleep(interval)


def wait_for_port(host: str, port: int, timeout: float = 60.0,
                  proc: Optional[subprocess.Popen] = None,
                  log: Optional[Callable[[], str]] = None) -> None:
    """Wait until ``host:port`` accepts connections; fail early if ``proc`` exits."""

    def up() -> bool:
        if proc is not None and proc.poll() is not None:
            text = log() if log is not None else ""
            raise AssertionError(
                f"server process exited with code {proc.returncode} before port {port} "
                f"answered; its output:\n{text}")
        return port_answers(host, port)

    deadline = time.monotonic() + timeout
    while not up():
        if time.monotonic() > deadline:
            text = log() if log is not None else ""
            raise AssertionError(f"nothing answered on {host}:{port} after {timeout:.0f} s; "
                                 f"server output:\n{text}")
        time.sleep(0.1)


# --------------------------------------------------------------------------- subprocess


class ServerProcess:
    """``python -m app serve`` on a free port, output captured to ``log_path``.

    Use as a context manager; ``.url`` is the page address. On exit the process (only
    the one started here, by its pid) is terminated, then killed if it hangs.
    """

    def __init__(self, *extra_args: str, port: Optional[int] = None, host: str = "127.0.0.1",
                 timeout: float = 90.0, log_dir: Optional[Path] = None) -> None:
        self.host = host
        self.port = port or free_port(host)
        self.args = [sys.executable, "-m", "app", "serve", "--host", host,
                     "--port", str(self.port), "--rerun", "off", *extra_args]
        self.timeout = timeout
        log_dir = Path(log_dir or tempfile.mkdtemp(prefix="psmc-serve-"))
        log_dir.mkdir(parents=True, exist_ok=True)
        self.log_path = log_dir / f"serve-{self.port}.log"
        self.proc: Optional[subprocess.Popen] = None

    @property
    def url(self) -> str:
        return f"http://{self.host}:{self.port}/"

    def log_text(self) -> str:
        try:
            return self.log_path.read_text(errors="replace")[-6000:]
        except OSError:
            return "<no log>"

    def __enter__(self) -> "ServerProcess":
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        self._log = open(self.log_path, "wb")
        self.proc = subprocess.Popen(self.args, cwd=REPO, stdout=self._log,
                                     stderr=subprocess.STDOUT, env=env)
        try:
            wait_for_port(self.host, self.port, self.timeout, proc=self.proc, log=self.log_text)
        except BaseException:
            self.__exit__(None, None, None)
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        if self.proc is not None:
            stop_process(self.proc, signal.SIGTERM, timeout=10.0)
        self._log.close()


# --------------------------------------------------------------------------- fake client


class FakeViserClient:
    """A headless stand-in for a browser tab: connects to a viser server over its
    websocket and sends the same messages the web client sends.

    Incoming messages are drained in a background thread (and counted), so the server
    never blocks on this client. ``close()`` drops the connection, as closing a tab does.
    """

    #: server -> client message types kept (decoded) in ``self.messages``.
    KEEP = ("NotificationShowMessage", "FileTransferStartDownload", "FileTransferPart",
            "FileTransferPartAck", "GuiUpdateMessage")

    def __init__(self, port: int, host: str = "127.0.0.1", timeout: float = 20.0) -> None:
        import viser
        import websockets.sync.client

        self.messages: list[dict] = []

        self._ws = websockets.sync.client.connect(
            f"ws://{host}:{port}", subprotocols=[f"viser-v{viser.__version__}"],
            open_timeout=timeout, max_size=None)
        self.received_bytes = 0
        self.received_frames = 0
        self.closed = False
        self._thread = threading.Thread(target=self._drain, daemon=True)
        self._thread.start()
        # viser counts a websocket as a connected client (on_client_connect, GUI
        # callbacks, synthesized drag ends on disconnect) only after its first camera
        # message, which the web client sends as soon as it renders.
        self.send_camera()

    def send_camera(self, position=(1.5, -1.5, 1.2), look_at=(0.0, 0.0, 0.4)) -> None:
        """Report a viewer camera pose, as the web client does on load and on orbit."""
        from viser import _messages as m

        self.send(m.ViewerCameraMessage(
            wxyz=(1.0, 0.0, 0.0, 0.0), position=tuple(map(float, position)), fov=1.0,
            near=0.01, far=100.0, image_height=800, image_width=1280,
            look_at=tuple(map(float, look_at)), up_direction=(0.0, 0.0, 1.0)))

    def _drain(self) -> None:
        try:
            for frame in self._ws:
                self.received_frames += 1
                self.received_bytes += len(frame)
                self._decode(frame)
        except Exception:
            pass
        self.closed = True

    def _decode(self, frame: bytes) -> None:
        """Keep the messages listed in KEEP. Wire format (viser infra): 8-byte inner
        length, 8-byte compressed length, zstd-compressed msgpack, raw binary buffers."""
        import msgspec.msgpack
        import zstandard

        if not isinstance(frame, bytes) or len(frame) < 16:
            return
        n_inner = int.from_bytes(frame[:8], "little")
        n_comp = int.from_bytes(frame[8:16], "little")
        inner = zstandard.ZstdDecompressor().decompress(frame[16:16 + n_comp],
                                                         max_output_size=n_inner)
        payload = msgspec.msgpack.decode(inner)
        for msg in payload.get("messages", ()):
            if isinstance(msg, dict) and msg.get("type") in self.KEEP:
                self.messages.append(msg)

    def notifications(self) -> list[tuple[str, str]]:
        """(title, body) of every notification this tab was shown."""
        return [(m["props"]["title"], m["props"]["body"]) for m in list(self.messages)
                if m["type"] == "NotificationShowMessage"]

    def gui_values(self, uuid: str) -> list:
        """Values the server pushed to this tab for the GUI element ``uuid`` (oldest first)."""
        return [m["updates"]["value"] for m in list(self.messages)
                if m["type"] == "GuiUpdateMessage" and m.get("uuid") == uuid
                and "value" in m.get("updates", {})]

    def downloads(self) -> dict[str, bytes]:
        """Files the server sent to this tab (``send_file_download``), complete ones only."""
        starts = {m["transfer_uuid"]: m for m in list(self.messages)
                  if m["type"] == "FileTransferStartDownload"}
        parts: dict[str, dict[int, bytes]] = {}
        for m in list(self.messages):
            if m["type"] == "FileTransferPart" and m["transfer_uuid"] in starts:
                parts.setdefault(m["transfer_uuid"], {})[m["part_index"]] = bytes(m["content"])
        out = {}
        for tid, start in starts.items():
            got = parts.get(tid, {})
            if len(got) == start["part_count"]:
                out[start["filename"]] = b"".join(got[i] for i in range(start["part_count"]))
        return out

    def send(self, message: Any) -> None:
        """Send a viser ``Message`` the way the JS client does (plain msgpack)."""
        import msgspec.msgpack

        self._ws.send(msgspec.msgpack.encode(message.as_serializable_dict()))

    def drag(self, name: str, positions: list, wxyz=(1.0, 0.0, 0.0, 0.0),
             end: bool = True) -> None:
        """Drag the transform control ``name`` through ``positions`` (world, metres)."""
        from viser import _messages as m

        self.send(m.TransformControlsDragStartMessage(name=name))
        for pos in positions:
            self.send(m.TransformControlsUpdateMessage(
                name=name, wxyz=tuple(float(x) for x in wxyz),
                position=tuple(float(x) for x in pos)))
        if end:
            self.send(m.TransformControlsDragEndMessage(name=name))

    def set_gui(self, uuid: str, value: Any) -> None:
        """Edit a GUI input as a user would (``GuiUpdateMessage`` from the client)."""
        from viser import _messages as m

        self.send(m.GuiUpdateMessage(uuid=uuid, updates={"value": value}))

    def click(self, uuid: str) -> None:
        self.set_gui(uuid, True)

    def upload(self, uuid: str, filename: str, content: bytes, chunk: int = 4096) -> None:
        """Upload a file through the upload button ``uuid``, in parts as the web client does."""
        import uuid as uuid_mod

        from viser import _messages as m

        tid = str(uuid_mod.uuid4())
        parts = [content[i:i + chunk] for i in range(0, len(content), chunk)]
        self.send(m.FileTransferStartUpload(
            source_component_uuid=uuid, transfer_uuid=tid, filename=filename,
            mime_type="application/toml", part_count=len(parts), size_bytes=len(content)))
        for i, part in enumerate(parts):
            self.send(m.FileTransferPart(source_component_uuid=uuid, transfer_uuid=tid,
                                         part_index=i, content=part))

    def close(self) -> None:
        try:
            self._ws.close()
        finally:
            self._thread.join(timeout=5)
            self.closed = True

    def __enter__(self) -> "FakeViserClient":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# --------------------------------------------------------------------------- browser


def launch_chromium(playwright: Any) -> Any:
    """Debian's chromium with docs/design.md's flags. Missing chromium is a failure, not a skip."""
    import pytest

    if not (os.path.isfile(CHROMIUM) and os.access(CHROMIUM, os.X_OK)):
        pytest.fail(f"{CHROMIUM} not found: the browser tests need Debian's chromium "
                    "(`apt-get install -y chromium`; .ci/run installs it). Not skipping.",
                    pytrace=False)
    return playwright.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)


@contextmanager
def served_app(preset: Optional[str] = None, paused: bool = False) -> Iterator[Any]:
    """``serve(..., rerun="off", block=False)``: the code path of ``psmc-tuner serve --rerun
    off``, in process so a test can read the simulation; stopped on exit.

    Software WebGL (swiftshader) on 2 cores: viser's default HDRI environment map costs
    10-30 s of prefiltering before the first lit frame, and shadow maps make each frame of
    the ~190k-triangle scene 2-3x slower, so both are off unless
    ``PSMC_BROWSER_FULL_GRAPHICS=1`` (for screenshots with the full look). Every node of
    the scene is the one users get. ``paused``: the sim stops playing, so the page idles
    between the test's actions (every playwright action waits for frames)."""
    kwargs = {} if preset is None else {"preset": preset}
    app = serve(host="127.0.0.1", port=free_port(), rerun="off", block=False, **kwargs)
    try:
        if not os.environ.get("PSMC_BROWSER_FULL_GRAPHICS"):
            app.server.scene.configure_environment_map(hdri=None)
            app.server.scene.configure_default_lights(enabled=True, cast_shadow=False)
        if paused:
            app.sim.pause()
        yield app
    finally:
        app.close()
        app.sim.stop()
        app.server.stop()


@contextmanager
def app_tab(app: Any, browser: Any = None, viewport: dict = VIEWPORT) -> Iterator[Any]:
    """A chromium tab on ``app`` (a 60 s default timeout); a browser of its own unless
    ``browser`` is given. Closed on exit."""
    from playwright.sync_api import sync_playwright

    def _open(b):
        context = b.new_context(viewport=viewport)
        pg = context.new_page()
        pg.set_default_timeout(60_000)
        pg.goto(f"http://127.0.0.1:{app.server.get_port()}/")
        return context, pg

    if browser is not None:
        context, pg = _open(browser)
        try:
            yield pg
        finally:
            context.close()
        return
    with sync_playwright() as pw:
        b = launch_chromium(pw)
        try:
            context, pg = _open(b)
            yield pg
            context.close()
        finally:
            b.close()


def screenshot_dir() -> Path:
    """``$PSMC_SCREENSHOT_DIR`` or ``<tmp>/psmc-screenshots``; created if missing."""
    d = Path(os.environ.get("PSMC_SCREENSHOT_DIR")
             or Path(tempfile.gettempdir()) / "psmc-screenshots")
    d.mkdir(parents=True, exist_ok=True)
    return d


def scene_clip(viewport: dict = VIEWPORT) -> dict:
    """The page area measured for "the 3D canvas is not blank": all of it except the
    bottom strip where viser draws its orientation gizmo (bottom left)."""
    w, h = viewport["width"], viewport["height"]
    return {"x": 0, "y": 0, "width": w, "height": h - 110}


#: CSS that hides everything but the 3D view: visibility is inherited, and only the
#: canvas marked by MARK_WEBGL_JS opts back in (uPlot's plots are canvases too).
CANVAS_ONLY_CSS = ("* { visibility: hidden !important; } "
                   "canvas[data-psmc-3d] { visibility: visible !important; }")
#: Marks the canvas with the largest drawing buffer, which is viser's three.js view
#: (viser also keeps a zero-sized full-page canvas; uPlot's are small).
MARK_WEBGL_JS = """() => { let best = null, area = 0;
  for (const c of document.querySelectorAll('canvas')) {
    if (c.width * c.height > area) { area = c.width * c.height; best = c; } }
  if (best) best.setAttribute('data-psmc-3d', '1'); return area; }"""


def canvas_screenshot(page: Any, clip: Optional[dict] = None, timeout: float = 60_000) -> bytes:
    """PNG of what the 3D view drew in ``clip``: HTML overlays and the plot canvases are
    hidden for the shot, so panels and text cannot make a blank 3D view look drawn."""
    assert page.evaluate(MARK_WEBGL_JS) > 0, "the page has no canvas"
    style = page.add_style_tag(content=CANVAS_ONLY_CSS)
    try:
        return page.screenshot(clip=clip or scene_clip(page.viewport_size or VIEWPORT),
                               timeout=timeout)
    finally:
        style.evaluate("e => e.remove()")


def pixel_variance(png: bytes) -> float:
    """Variance of the grey levels (0..255) of a PNG image."""
    from PIL import Image

    img = np.asarray(Image.open(io.BytesIO(png)).convert("L"), dtype=float)
    return float(img.var())


def label_row(page: Any, label: str) -> Any:
    """The panel row (label + input) of a viser GUI element whose label is ``label``."""
    exact = re.compile(rf"^\s*{re.escape(label)}\s*$")
    return page.locator("label").filter(has_text=exact).first.locator(
        "xpath=ancestor::div[.//input][1]")


def visible_input(row: Any) -> Any:
    """The typeable input of a panel row (sliders also carry a hidden input)."""
    return row.locator("input:not([type=hidden])").first


def type_into(page: Any, label: str, value: str) -> None:
    """Type ``value`` into the box of the panel row ``label`` and press Enter, as a user does."""
    box = visible_input(label_row(page, label))
    box.fill(value)
    box.press("Enter")
