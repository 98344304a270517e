"""Hostile clients for ``test_hostile.py`` (and, run as a script, for a before/after count).

:func:`run_probes` sends every kind of bad value to every server-scoped panel widget from
a raw websocket client (viser's own message classes, msgpack, what a browser tab sends),
plus uploads, drags, a tab that never sent its camera message and a share-tunnel request,
while two well-behaved tabs watch. It returns what happened (:class:`Outcome`): messages
sent, tracebacks seen, watching tabs dropped, bad values the watching tabs were sent,
widgets left at a value other than the one before, notices the sender got.

``python tests/hostile_probes.py`` serves the app of whatever code is on ``PYTHONPATH``
(``--rerun off``) and prints the counts: run it on the code before and after a change.
"""

from __future__ import annotations

import dataclasses
import io
import logging
import math
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
if __name__ == "__main__":  # the before/after count: the code in the working directory
    sys.path.insert(0, os.getcwd())
from browser_util import FakeViserClient, free_port, wait_until  # noqa: E402

from app.server.app import serve  # noqa: E402
from app.server.panel_ranges import GAIN_SLIDERS  # noqa: E402

BIG_TEXT = "x" * 1_000_000
NAN, INF = float("nan"), float("inf")
#: Buttons never pressed by the probes (a valid click starts real work).
SKIP_CLICK = ("compute map",)


class SilentTab(FakeViserClient):
    """A websocket that never sends viser's camera message (not a 'client' for viser)."""

    def send_camera(self, *args, **kwargs) -> None:  # noqa: D102
        return None


def bad_values(handle) -> list[Any]:
    """Values a browser would never send ``handle`` (by the type of its value)."""
    kind = type(handle).__name__
    current = handle.value
    if kind == "GuiButtonHandle":
        return ["yes", 2, None]
    if isinstance(current, bool):
        return ["yes", 2, None]
    if isinstance(current, str):
        if kind == "GuiDropdownHandle":
            return ["bogus", "99 x", "/etc/passwd", "/dev/zero", 5, None, BIG_TEXT]
        return [BIG_TEXT, 7, None]
    if isinstance(current, tuple):
        return [[NAN, 0.0, 0.0], [1e308, 0.0, 0.0], [1.0, 2.0], "abc"]
    if isinstance(current, int):
        return [float(2**64), 1e300, -1e300, 1.5, NAN, "3", None]
    if isinstance(current, float):
        hi = getattr(handle, "max", None)
        extra = [float(hi) * 10 + 1] if isinstance(hi, (int, float)) else []
        return [NAN, INF, -INF, 1e308, -1e308, "abc", None, *extra]
    return []


def editable_widgets(app) -> dict[str, Any]:
    """uuid -> handle of every server-scoped input the panel shows (upload excluded)."""
    out = {}
    for uuid, h in dict(app.server.gui._gui_input_handle_from_uuid).items():
        kind = type(h).__name__
        if kind in ("GuiUploadButtonHandle", "GuiProgressBarHandle"):
            continue
        if kind == "GuiButtonHandle" and h.label in SKIP_CLICK:
            continue
        out[uuid] = h
    return out


def _plain(v):
    return list(v) if isinstance(v, (tuple, list)) else v


def _same(a, b) -> bool:
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b


def _is_bad_for(handle, value) -> bool:
    """Whether ``value`` (as pushed to a tab) is one of the probes' bad values."""
    return any(_same(value, b) or (isinstance(b, list) and _same(value, list(b)))
               for b in bad_values(handle)) or (isinstance(value, float) and not math.isfinite(
                   value)) or (isinstance(value, int) and not -(2**63) <= value < 2**64)


@dataclasses.dataclass
class Outcome:
    messages: int = 0
    tracebacks: int = 0
    tabs_dropped: int = 0
    bad_values_pushed: int = 0
    widgets_changed: list = dataclasses.field(default_factory=list)
    notices: int = 0
    files_opened: list = dataclasses.field(default_factory=list)
    t_advanced: bool = False
    gains_finite: bool = True
    gains_changed: bool = False
    not_restored: list = dataclasses.field(default_factory=list)
    gains_beyond_sliders: list = dataclasses.field(default_factory=list)

    def line(self) -> str:
        return (f"messages {self.messages}, tracebacks {self.tracebacks}, watching tabs "
                f"dropped {self.tabs_dropped}, bad values pushed to them "
                f"{self.bad_values_pushed}, widgets left changed {len(self.widgets_changed)}, "
                f"notices {self.notices}, forbidden files opened {len(self.files_opened)}, "
                f"not restored {len(self.not_restored)}, t advancing {self.t_advanced}, "
                f"gains finite {self.gains_finite}, gains changed {self.gains_changed}, "
                f"gains beyond the sliders {self.gains_beyond_sliders}")


_opened: list[str] = []
_watch: set[str] = set()


def _audit(event: str, args) -> None:
    if event == "open" and _watch:
        path = str(args[0]) if args and args[0] is not None else ""
        if path in _watch:
            _opened.append(path)


def _toml(text: str) -> bytes:
    return text.encode()


def upload_probes() -> list[tuple[str, bytes]]:
    q0 = '[controller]\nvariant = "psmc2+aff"\n[plant]\nkind = "arm"\nq0 = [1e308, 0, 0, 0, 0, 0]\n'
    return [
        ("nested.toml", _toml('[controller]\nvariant = "psmc2"\nx = ' + "[" * 10000 + "]" * 10000)),
        ("q0.toml", _toml(q0)),
        ("dt6.toml", _toml('dt = 1e-6\n[controller]\nvariant = "psmc2+aff"\n')),
        ("dt9.toml", _toml('dt = 1e-9\n[controller]\nvariant = "psmc2+aff"\n')),
        ("big.toml", b"# " + b"x" * (3 << 19)),  # 1.5 MiB
    ]


def run_probes(app, settle: float = 3.0) -> Outcome:
    """Send every probe to ``app`` (a served TunerApp) and return what happened."""
    from viser import _messages as m

    out = Outcome()
    port = app.server.get_port()
    tmp = Path(tempfile.mkdtemp(prefix="psmc-hostile-"))
    outside = tmp / "outside.toml"
    outside.write_text('[controller]\nvariant = "spid"\n')
    link = tmp / "link.toml"
    link.symlink_to(outside)
    _watch.update({str(outside), str(link), "/dev/zero", "/etc/passwd"})
    sys.addaudithook(_audit)
    log_buf = io.StringIO()
    handler = logging.StreamHandler(log_buf)
    handler.setLevel(logging.ERROR)
    logging.getLogger().addHandler(handler)
    stderr = sys.stderr
    err_buf = io.StringIO()

    class Tee(io.TextIOBase):
        def write(self, s):
            err_buf.write(s)
            return stderr.write(s)

        def flush(self):
            stderr.flush()

    sys.stderr = Tee()
    watchers = [FakeViserClient(port), FakeViserClient(port)]
    attacker = FakeViserClient(port)
    silent = SilentTab(port)
    try:
        wait_until(lambda: len(app.server.get_clients()) >= 3, 20, "three tabs connected")
        widgets = editable_widgets(app)
        before = {u: h.value for u, h in widgets.items()}
        gains_before = app.sim.gains
        t0 = app.sim.snapshot()["t"]

        def send(client, msg):
            client.send(msg)
            out.messages += 1

        for uuid, h in widgets.items():
            for v in bad_values(h):
                send(attacker, m.GuiUpdateMessage(uuid=uuid, updates={"value": v}))
            if not isinstance(h.value, bool) and type(h).__name__ != "GuiButtonHandle":
                send(attacker, m.GuiUpdateMessage(uuid=uuid, updates={"value": h.value,
                                                                       "min": -1e9}))
        preset = app.preset_dropdown._impl.uuid
        for path in (str(outside), str(link), "/dev/zero", "/etc/passwd"):
            send(attacker, m.GuiUpdateMessage(uuid=preset, updates={"value": path}))
            attacker.click(app.load_button._impl.uuid)
            out.messages += 1
        scale = app.scale_number._impl.uuid
        for factor in (1e300, 1e6, 10.0):
            send(attacker, m.GuiUpdateMessage(uuid=scale, updates={"value": factor}))
            attacker.click(app.scale_button._impl.uuid)
            out.messages += 1
        send(silent, m.GuiUpdateMessage(uuid=app.sliders["K"]._impl.uuid,
                                        updates={"value": 12345.0}))
        for name, content in upload_probes():
            attacker.upload(app.import_button._impl.uuid, name, content, chunk=512 * 1024)
            out.messages += 1 + max(1, math.ceil(len(content) / (512 * 1024)))
        # an upload that lies about its size: declares 100 bytes, sends 1.5 MiB
        import uuid as uuid_mod

        tid = str(uuid_mod.uuid4())
        send(attacker, m.FileTransferStartUpload(
            source_component_uuid=app.import_button._impl.uuid, transfer_uuid=tid,
            filename="liar.toml", mime_type="text/plain", part_count=3, size_bytes=100))
        for i in range(3):
            send(attacker, m.FileTransferPart(source_component_uuid=app.import_button._impl.uuid,
                                              transfer_uuid=tid, part_index=i,
                                              content=b"y" * (512 * 1024)))
        for pos in ((NAN, 0.0, 0.0), (1e308, 0.0, 0.0)):
            attacker.drag("/hand", [pos], end=True)
            out.messages += 3
        import msgspec.msgpack  # frames viser decodes but with types no browser sends

        for raw in ({"type": "GuiUpdateMessage", "uuid": [1, 2], "updates": {"value": 1}},
                    {"type": "GuiUpdateMessage", "uuid": 7, "updates": {"value": 1}},
                    {"type": "GuiUpdateMessage", "uuid": app.sliders["K"]._impl.uuid,
                     "updates": [1]}):
            attacker._ws.send(msgspec.msgpack.encode(raw))
            out.messages += 1
        send(attacker, m.ShareUrlRequest())
        # let the server work through the probes: until the sender's notices stop coming
        # (at least ``settle`` s, at most 60 s; a loaded machine takes longer)
        start, last, still = time.monotonic(), -1, 0.0
        while time.monotonic() - start < 60.0:
            time.sleep(0.5)
            n = len(attacker.notifications())
            still = still + 0.5 if n == last else 0.0
            last = n
            if time.monotonic() - start >= settle and still >= 1.5:
                break
        # ---- what happened
        out.tabs_dropped = sum(w.closed for w in watchers)
        for w in watchers:
            for uuid, h in widgets.items():
                out.bad_values_pushed += sum(_is_bad_for(h, v) for v in w.gui_values(uuid))
        for uuid, h in widgets.items():
            # x10 is a valid entry (applying it is refused); a valid click sets True
            if h is app.scale_number or type(h).__name__ == "GuiButtonHandle":
                continue
            if not _same(h.value, before[uuid]):
                out.widgets_changed.append((h.label, before[uuid], h.value))
        out.notices = len(attacker.notifications())
        for uuid, h in widgets.items():  # the sender was sent the value in force back
            if type(h).__name__ == "GuiButtonHandle" or h is app.scale_number:
                continue
            pushed = attacker.gui_values(uuid)
            if not pushed or not _same(_plain(pushed[-1]), _plain(h.value)):
                out.not_restored.append(h.label)
        out.files_opened = sorted(set(_opened))
        t1 = app.sim.snapshot()["t"]
        out.t_advanced = t1 > t0
        import numpy as np

        g = app.sim.gains
        out.gains_finite = all(np.all(np.isfinite(getattr(g, n))) for n in "KBLMHJF")
        out.gains_changed = g != gains_before
        out.gains_beyond_sliders = [n for n, (lo, hi, _) in GAIN_SLIDERS.items()
                                    if not np.all((lo <= np.asarray(getattr(g, n)))
                                                  & (np.asarray(getattr(g, n)) <= hi))]
    finally:
        sys.stderr = stderr
        logging.getLogger().removeHandler(handler)
        _watch.clear()
        for c in (*watchers, attacker, silent):
            try:
                c.close()
            except Exception:  # noqa: BLE001
                pass
    out.tracebacks = err_buf.getvalue().count("Traceback") + log_buf.getvalue().count(
        "Traceback")
    return out


def main() -> int:  # pragma: no cover - the before/after measurement
    app = serve(host="127.0.0.1", port=free_port(), rerun="off", block=False)
    try:
        time.sleep(2.0)
        out = run_probes(app)
        print(out.line())
        for w in out.widgets_changed:
            print("  changed:", str(w)[:150])
        print("  files opened:", out.files_opened)
    finally:
        app.close()
        app.sim.stop()
        app.server.stop()
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
