"""What the server accepts from a client: one gate in front of every handler.

viser checks nothing a client sends: a dropdown's value outside its options, a number out
of its range (or 2**64, NaN, inf), a 1 MB string, a 100 MiB upload, a drag to NaN all reach
the app, and viser stores and re-sends an accepted GUI value to every tab *before* any
callback runs (an int beyond 64 bits then breaks the serialisation of every tab's
connection). So the check cannot live in the callbacks. :class:`ClientGuard` replaces
viser's own handlers of the client messages that change anything (``GuiUpdateMessage``,
uploads, the gizmo's drags, ...) by a wrapper that checks the message first:

- **GUI values** (:func:`check_value`): a dropdown's value must be one of its options, a
  number finite, of the widget's type (int or float) and within the widget's range (its
  ``min``/``max``, else :data:`NUMBER_BOUNDS` by label, else :data:`DEFAULT_BOUND`), a text
  at most :data:`TEXT_LIMIT` characters, a checkbox / button a bool, a vector of the right
  length; only the ``value`` property may be sent, and only to widgets a user edits. A
  refused value never reaches viser: the widget's value in force is sent back to every
  tab, the sender sees one notice, and one log line (≤ :data:`LOG_LIMIT` characters) says
  what was refused.
- **Uploads**: at most :data:`UPLOAD_CAP` bytes, enforced as the parts arrive (the declared
  size, then the running total); a transfer over the cap is dropped with its buffered parts;
  at most :data:`MAX_UPLOADS` under way per tab.
- **Drags of the gizmo**: finite, within :data:`POSITION_BOUND` metres.
- **A token** (``--token``): when set, a tab must enter it in its own *access token*
  field and press *unlock* (client-scoped widgets: no other tab sees them) before any of
  the above is accepted from it; until then it only watches.
- **viser's share tunnel** (a client's *ShareUrlRequest* would open a public URL through
  viser's relay): always refused.
- **Stalled clients**: a connection whose send buffer stays above :data:`STALL_BYTES` for
  :data:`STALL_SECONDS` (it reads nothing) is aborted; the others never wait for it.

:func:`guard_callback` is the other half: the wrapper around each panel callback (what
``PanelMixin.guarded`` returns), so a refused value (``ValueError``) or a failing handler
shows a notice, puts the panel back and never reaches viser's worker thread, even when
the notice or the re-sync fail themselves.
"""

from __future__ import annotations

import functools
import hmac
import inspect
import logging
import math
import threading
import time
import traceback
import weakref
from typing import Any, Callable

from controllers.errors import PsmcError

log = logging.getLogger(__name__)

#: Longest text a client may put in a text field [characters].
TEXT_LIMIT = 256
#: Longest log line about a refused message [characters].
LOG_LIMIT = 200
#: Largest upload [bytes] (1 MiB, the preset loader's limit too).
UPLOAD_CAP = 1 << 20
#: Uploads one tab may have under way at once (an abandoned one holds its parts until the
#: tab closes, so this bounds what a tab can make the server buffer: 2 MiB).
MAX_UPLOADS = 2
#: Largest websocket message a client may send [bytes] (the web client sends uploads in
#: 512 KiB parts; viser's own limit is 50 MiB).
MAX_MESSAGE_BYTES = 2 << 20
#: A gizmo drag farther than this from the origin is refused [m].
POSITION_BOUND = 10.0
#: |value| bound of a number widget without a range of its own or an entry below.
DEFAULT_BOUND = 1e9
#: Ranges of the panel's number fields that have no min/max of their own, by label.
NUMBER_BOUNDS: dict[str, tuple[float, float]] = {
    "all joints ×": (0.01, 100.0),
    "m": (1e-4, 1e4),
    "b": (0.0, 1e5),
    "hand stiffness": (0.0, 1e5),
    "hand damping": (0.0, 1e4),
    "hand force cap": (0.0, 1e4),
    "env stiffness": (0.0, 1e8),
    "env position": (-POSITION_BOUND, POSITION_BOUND),
    "f_d": (-1e4, 1e4),
    "f_d period": (0.0, 1e4),
    "hand amplitude": (0.0, 2.0),
    "hand frequency": (0.0, 20.0),
    "x from": (-1e9, 1e9),
    "x to": (-1e9, 1e9),
    "y from": (-1e9, 1e9),
    "y to": (-1e9, 1e9),
    "seconds per cell": (0.0, 20.0),
}
#: A connection whose send buffer holds more than STALL_BYTES for STALL_SECONDS is dropped.
STALL_BYTES = 256 * 1024
STALL_SECONDS = 10.0
#: How often the stall watchdog looks [s].
STALL_PERIOD = 0.25
#: Widget classes whose value a user edits (anything else refuses client updates).
EDITABLE = ("GuiCheckboxHandle", "GuiTextHandle", "GuiNumberHandle", "GuiSliderHandle",
            "GuiVector2Handle", "GuiVector3Handle", "GuiButtonHandle", "GuiDropdownHandle",
            "GuiButtonGroupHandle")
_INT64 = (-(2**63), 2**63 - 1)


class Refused(PsmcError, ValueError):
    """A client value the server does not accept (the message is the reason)."""


def short(value: Any, limit: int = 40) -> str:
    """``repr(value)`` cut to ``limit`` characters (a 1 MB string is not echoed whole)."""
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 1] + "…"


def widget_range(handle) -> tuple[float, float]:
    """``(lo, hi)`` a number widget accepts: its own min/max, else NUMBER_BOUNDS[label]."""
    lo, hi = NUMBER_BOUNDS.get(getattr(handle, "label", ""), (-DEFAULT_BOUND, DEFAULT_BOUND))
    own_lo, own_hi = getattr(handle, "min", None), getattr(handle, "max", None)
    if isinstance(own_lo, (int, float)):
        lo = float(own_lo)
    if isinstance(own_hi, (int, float)):
        hi = float(own_hi)
    return lo, hi


def _number(value: Any, current: Any, lo: float, hi: float, what: str):
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise Refused(f"{what} must be a number, got {short(value)}")
    if isinstance(current, int) and not isinstance(current, bool):
        if isinstance(value, float):
            if not (math.isfinite(value) and value == int(value)):
                raise Refused(f"{what} must be a whole number, got {short(value)}")
            value = int(value)
        if not _INT64[0] <= value <= _INT64[1] or not lo <= value <= hi:
            raise Refused(f"{what} = {short(value)} is outside [{lo:g}, {hi:g}]")
        return value
    value = float(value)
    if not math.isfinite(value):
        raise Refused(f"{what} must be finite, got {value!r}")
    slack = 1e-9 * max(1.0, hi - lo)  # a browser's step rounding (0.1 + 0.2), clamped
    if not lo - slack <= value <= hi + slack:
        raise Refused(f"{what} = {value:g} is outside [{lo:g}, {hi:g}]")
    return min(max(value, lo), hi)


def check_value(handle, value: Any) -> Any:
    """The value ``handle`` may take from a client (normalised: an integral float for an int
    widget becomes an int), or :class:`Refused` with a one-line reason."""
    kind = type(handle).__name__
    label = getattr(handle, "label", "") or kind
    if kind not in EDITABLE:
        raise Refused(f"{label!r} ({kind}) is not edited by clients")
    current = handle.value
    if kind == "GuiButtonHandle" or isinstance(current, bool):
        if not isinstance(value, bool):
            raise Refused(f"{label!r} takes true or false, got {short(value)}")
        return value
    if isinstance(current, str):
        if not isinstance(value, str):
            raise Refused(f"{label!r} takes text, got {short(value)}")
        options = getattr(handle, "options", None)
        if options is not None and kind in ("GuiDropdownHandle", "GuiButtonGroupHandle"):
            if value not in tuple(options):
                raise Refused(f"{label!r} = {short(value)} is not one of its options")
        elif len(value) > TEXT_LIMIT:
            raise Refused(f"{label!r}: text of {len(value)} characters; at most {TEXT_LIMIT}")
        return value
    if isinstance(current, tuple):
        if not isinstance(value, (list, tuple)) or len(value) != len(current):
            raise Refused(f"{label!r} takes {len(current)} numbers, got {short(value)}")
        lo, hi = NUMBER_BOUNDS.get(label, (-DEFAULT_BOUND, DEFAULT_BOUND))
        los = getattr(handle, "min", None) or (lo,) * len(current)
        his = getattr(handle, "max", None) or (hi,) * len(current)
        return tuple(_number(v, c, max(lo, float(a)), min(hi, float(b)), f"{label!r}[{i}]")
                     for i, (v, c, a, b) in enumerate(zip(value, current, los, his)))
    if isinstance(current, (int, float)):
        lo, hi = widget_range(handle)
        return _number(value, current, lo, hi, repr(label))
    raise Refused(f"{label!r} holds a {type(current).__name__}; not edited by clients")


# ------------------------------------------------------------------------ callbacks
_logged_once: set[tuple[str, str]] = set()


def _callback_name(fn: Callable) -> str:
    while isinstance(fn, functools.partial):
        fn = fn.func
    return getattr(fn, "__qualname__", None) or getattr(fn, "__name__", None) or repr(fn)


def guard_callback(app, fn: Callable) -> Callable:
    """``fn`` wrapped for viser: a ``ValueError`` is a yellow *Refused* notice, any other
    exception a red *Error* notice (its traceback logged once per callback and exception
    type, then one line); either way the panel is re-synced. The notice and the re-sync
    are tried separately, so a failure in one still leaves the other (and viser's thread
    never sees an exception)."""
    name = _callback_name(fn)

    def wrapper(event=None, *args, **kwargs):
        if getattr(app, "_syncing", False):
            return None
        client = getattr(event, "client", None)
        try:
            return fn(event, *args, **kwargs)
        except ValueError as exc:
            title, body, color = "Refused", str(exc), "yellow"
            log.info("%s", f"callback {name} refused: {exc}"[:LOG_LIMIT])
        except Exception as exc:  # noqa: BLE001 - never let a callback kill the server
            title, body, color = "Error", f"{type(exc).__name__}: {exc}", "red"
            key = (name, type(exc).__name__)
            if key not in _logged_once:
                _logged_once.add(key)
                log.error("callback %s failed:\n%s", name, traceback.format_exc())
            else:
                log.error("%s", f"callback {name} failed again: {body}"[:LOG_LIMIT])
        _safely(app.notify, title, body[:LOG_LIMIT * 2], client=client, color=color)
        _safely(app.sync_panel)
        return None

    wrapper.__name__ = getattr(fn, "__name__", name)
    wrapper.__qualname__ = name
    wrapper.__wrapped__ = fn  # type: ignore[attr-defined]
    return wrapper


def _safely(fn: Callable, *args, **kwargs) -> Any:
    """``fn(*args, **kwargs)``, or None (logged once per line) if it raises."""
    try:
        return fn(*args, **kwargs)
    except Exception:  # noqa: BLE001 - the except path must not raise
        log.error("%s", f"{_callback_name(fn)} failed in a callback's error path: "
                        f"{traceback.format_exc(limit=1).splitlines()[-1]}"[:LOG_LIMIT])


# ------------------------------------------------------------------------ messages
#: The guard installed on each viser server (one gate per server, whoever built it).
_GUARDS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


class ClientGuard:
    """The gate in front of viser's handlers of client messages (see the module doc).

    ``app`` is the :class:`~app.server.app.TunerApp` (for ``notify``); ``token``: the
    access token (None: every tab may edit). ``refused`` counts refused messages.
    """

    def __init__(self, app, server, token: str | None = None,
                 stall_seconds: float = STALL_SECONDS) -> None:
        from viser import _messages as m

        self.app, self.server, self.token = app, server, token or None
        self.stall_seconds = float(stall_seconds)
        self.refused = 0
        self.dropped: list[int] = []  # client ids dropped as stalled
        self.authorized: set[int] = set()
        self._uploads: dict[str, list] = {}  # transfer uuid -> [client id, declared, received]
        self._lock = threading.Lock()
        self._stop = threading.Event()
        previous = _GUARDS.get(server)
        if previous is not None:  # a second app on the same server (the bench): one gate
            previous.close()
        _GUARDS[server] = self
        ws = server._websock_server
        self._ws = ws
        self._originals: list[tuple[list, Callable, Callable]] = []
        gui = server.gui
        wrap = {
            m.GuiUpdateMessage: self._gui_update,
            m.FileTransferStartUpload: self._upload_start,
            m.FileTransferPart: self._upload_part,
            m.TransformControlsUpdateMessage: self._transform_update,
        }
        for cls, handlers in ws._incoming_handlers.items():
            for i, cb in enumerate(list(handlers)):
                if cls in (m.ShareUrlRequest, m.ShareUrlDisconnect):
                    handlers[i] = self._wrapped(self._never, cb)
                elif cls in wrap:
                    handlers[i] = self._wrapped(wrap[cls], cb)
                else:
                    handlers[i] = self._wrapped(self._auth_only, cb)
                self._originals.append((handlers, handlers[i], cb))
        self._gui = gui
        server.on_client_connect(self._on_connect)
        server.on_client_disconnect(self._on_disconnect)
        self._watchdog = threading.Thread(target=self._watch, name="psmc-stall", daemon=True)
        self._watchdog.start()

    # -------------------------------------------------------------- plumbing
    @staticmethod
    def _wrapped(check: Callable, original: Callable) -> Callable:
        is_async = inspect.iscoroutinefunction(original)

        async def gate(client_id, message):
            try:
                if not check(client_id, message):
                    return
            except Exception as exc:  # noqa: BLE001 - what no check foresaw is not passed on
                key = ("client guard", type(exc).__name__)
                if key not in _logged_once:
                    _logged_once.add(key)
                    log.error("client guard: message refused on an error:\n%s",
                              traceback.format_exc())
                else:
                    log.warning("%s", f"client guard: {type(message).__name__} refused "
                                      f"({type(exc).__name__}: {exc})"[:LOG_LIMIT])
                return
            if is_async:
                await original(client_id, message)
            else:
                original(client_id, message)

        return gate

    def may_edit(self, client_id) -> bool:
        return self.token is None or client_id in self.authorized

    def _client(self, client_id):
        return self.server._connected_clients.get(client_id)

    def _refuse(self, client_id, what: str, why: str) -> None:
        self.refused += 1
        log.warning("%s", f"refused from client {client_id}: {what}: {why}"[:LOG_LIMIT])
        client = self._client(client_id)
        self.app.messages.append(("Refused", why))  # a bounded deque: a flood cannot grow it
        if client is not None:  # straight to the tab, not to every tab
            try:
                client.add_notification("Refused", why, color="yellow", auto_close_seconds=6.0)
            except Exception:  # noqa: BLE001
                pass

    def _restore(self, handle) -> None:
        """Send the value in force of ``handle`` to every tab (the sender showed its own)."""
        from viser import _messages as m

        self._ws.queue_message(m.GuiUpdateMessage(handle._impl.uuid, {"value": handle.value}))

    # -------------------------------------------------------------- checks
    def _never(self, client_id, message) -> bool:
        """viser's share tunnel (a public URL through viser's relay) is never opened."""
        self._refuse(client_id, type(message).__name__, "this server is not shared publicly")
        return False

    def _auth_only(self, client_id, message) -> bool:
        if self.may_edit(client_id):
            return True
        name = type(message).__name__
        if name in ("TransformControlsDragStartMessage",):
            self._refuse(client_id, name, "enter the access token first (panel, top)")
        return False

    def _gui_update(self, client_id, message) -> bool:
        if not isinstance(message.uuid, str):
            return False
        handle = self._gui._gui_input_handle_from_uuid.get(message.uuid)
        if handle is None:  # not a server-scoped widget (a tab's own, or gone): viser's
            return True     # handler ignores what it does not know
        label = getattr(handle, "label", "") or type(handle).__name__
        try:
            if not self.may_edit(client_id):
                raise Refused("enter the access token first (panel, top); nothing was changed")
            if self._client(client_id) is None:
                raise Refused("the tab has not finished connecting")
            updates = message.updates
            if not isinstance(updates, dict) or set(updates) != {"value"}:
                raise Refused(f"{label!r}: only its value may be set")
            try:
                updates["value"] = check_value(handle, updates["value"])
            except Refused as exc:  # the value itself: in the panel's own wording, if any
                explain = getattr(self.app, "refusal_text", None)
                why = explain and _safely(explain, handle, updates["value"])
                raise Refused(why or str(exc)) from None
        except Refused as exc:
            self._refuse(client_id, f"{label!r} = {short(message.updates)}", str(exc))
            self._restore(handle)
            return False
        return True

    def _upload_start(self, client_id, message) -> bool:
        handle = self._gui._gui_input_handle_from_uuid.get(message.source_component_uuid)
        why = None
        if not self.may_edit(client_id):
            why = "enter the access token first (panel, top)"
        elif handle is None or type(handle).__name__ != "GuiUploadButtonHandle":
            why = "no such upload button"
        elif not isinstance(message.size_bytes, int) or not 0 <= message.size_bytes <= UPLOAD_CAP:
            why = (f"upload of {short(message.size_bytes)} bytes; at most "
                   f"{UPLOAD_CAP // 1024} KiB")
        elif not isinstance(message.part_count, int) or not (
                0 <= message.part_count <= max(1, message.size_bytes)):
            why = f"bad part count {short(message.part_count)}"
        with self._lock:
            busy = sum(s[0] == client_id for s in self._uploads.values())
            if why is None and busy >= MAX_UPLOADS:
                why = f"{busy} uploads of this tab under way; at most {MAX_UPLOADS}"
            if why is None:
                self._uploads[message.transfer_uuid] = [client_id, message.size_bytes, 0]
        if why is not None:
            self._refuse(client_id, f"upload {short(message.filename)}", why)
            return False
        return True

    def _upload_part(self, client_id, message) -> bool:
        with self._lock:
            state = self._uploads.get(message.transfer_uuid)
            if state is None or state[0] != client_id:
                return False  # never accepted (or dropped): ignore, buffer nothing
            size = len(message.content) if isinstance(message.content, bytes) else UPLOAD_CAP + 1
            state[2] += size
            over = state[2] > state[1] or state[2] > UPLOAD_CAP
            done = state[2] == state[1]
            if over or done:
                del self._uploads[message.transfer_uuid]
        if over:
            self._gui._current_file_upload_states.pop(message.transfer_uuid, None)
            self._refuse(client_id, "upload", f"upload larger than it declared or than "
                         f"{UPLOAD_CAP // 1024} KiB; dropped")
            return False
        return True

    def _transform_update(self, client_id, message) -> bool:
        if not self.may_edit(client_id):
            return False
        values = (*message.position, *message.wxyz)
        ok = len(message.position) == 3 and len(message.wxyz) == 4 and all(
            isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
            for v in values) and all(abs(v) <= POSITION_BOUND for v in message.position)
        if not ok:
            self.refused += 1
            log.warning("%s", f"refused drag from client {client_id}: "
                              f"{short(message.position)}"[:LOG_LIMIT])
        return ok

    # -------------------------------------------------------------- token
    def _tab_update(self, client):
        """The check of a tab's own (client-scoped) widgets' updates: the same rules."""
        def check(client_id, message) -> bool:
            if not isinstance(message.uuid, str):
                return False
            handle = client.gui._gui_input_handle_from_uuid.get(message.uuid)
            if handle is None:
                return True
            try:
                updates = message.updates
                if not isinstance(updates, dict) or set(updates) != {"value"}:
                    raise Refused("only a widget's value may be set")
                updates["value"] = check_value(handle, updates["value"])
            except Refused as exc:
                self._refuse(client_id, f"own widget = {short(message.updates)}", str(exc))
                return False
            return True

        return check

    def _on_connect(self, client) -> None:
        """Gate the tab's own handlers of GUI updates too; with a token: this tab's own
        (client-scoped, first in the panel) note, token field and *unlock* button; no other
        tab sees what it types."""
        from viser import _messages as m

        conn = getattr(client, "_websock_connection", None)
        handlers = getattr(conn, "_incoming_handlers", {}).get(m.GuiUpdateMessage, [])
        for i, cb in enumerate(list(handlers)):
            handlers[i] = self._wrapped(self._tab_update(client), cb)
        if self.token is None:
            return
        note = client.gui.add_markdown(
            "**View only**: enter the access token printed at the server's start, then "
            "press *unlock*, to change anything.", order=-3.0)
        field = client.gui.add_text("access token", "", order=-2.0,
                                    hint="printed by psmc-tuner serve at start (--token)")
        button = client.gui.add_button("unlock", order=-1.0)

        def unlock(event) -> None:
            value = field.value
            ok = len(value) <= TEXT_LIMIT and hmac.compare_digest(value.encode(),
                                                                   self.token.encode())
            if ok:
                self.authorized.add(client.client_id)
                for h in (note, field, button):
                    h.visible = False
                self.app.notify("Unlocked", "this tab may now change the simulation",
                                client=client, auto_close=3.0)
            else:
                self.refused += 1
                log.warning("%s", f"wrong access token from client {client.client_id}")
                self.app.notify("Refused", "wrong access token", client=client, color="yellow")

        button.on_click(unlock)

    def _on_disconnect(self, client) -> None:
        self.authorized.discard(client.client_id)
        with self._lock:
            for tid in [t for t, s in self._uploads.items() if s[0] == client.client_id]:
                del self._uploads[tid]

    # -------------------------------------------------------------- stalled clients
    def _watch(self) -> None:
        since: dict[int, float] = {}
        while not self._stop.wait(STALL_PERIOD):
            try:
                now = time.monotonic()
                live = dict(self._ws._live_connections)
                for cid in list(since):
                    if cid not in live:
                        del since[cid]
                for cid, conn in live.items():
                    transport = getattr(conn, "transport", None)
                    if transport is None or transport.is_closing():
                        continue
                    if transport.get_write_buffer_size() <= STALL_BYTES:
                        since.pop(cid, None)
                        continue
                    first = since.setdefault(cid, now)
                    if now - first >= self.stall_seconds:
                        del since[cid]
                        self.dropped.append(cid)
                        log.warning("%s", f"dropped client {cid}: its send buffer stayed over "
                                          f"{STALL_BYTES // 1024} KiB for "
                                          f"{self.stall_seconds:g} s (it reads nothing)")
                        loop = self._ws._background_event_loop
                        if loop is not None:
                            loop.call_soon_threadsafe(transport.abort)
            except Exception:  # noqa: BLE001 - the watchdog keeps watching
                log.error("stall watchdog:\n%s", traceback.format_exc())

    def close(self) -> None:
        """Stop the watchdog and give viser its own handlers back."""
        self._stop.set()
        self.token = None
        for handlers, gate, original in self._originals:
            for i, cb in enumerate(handlers):
                if cb is gate:
                    handlers[i] = original
        self._originals = []
        if _GUARDS.get(self.server) is self:
            del _GUARDS[self.server]


__all__ = ["ClientGuard", "Refused", "check_value", "guard_callback", "UPLOAD_CAP",
           "STALL_SECONDS", "STALL_BYTES", "TEXT_LIMIT"]
