"""``psmc-tuner serve``'s start-up checks: fail fast, with one line, before anything starts.

viser, given an address it cannot bind, tries the next port, up to 1000 times, and then
waits for ever (``--host 192.0.2.1`` never returned); a port in use silently moves the app
to the next free one; ``--port 70000`` raised ``OverflowError`` in viser's thread and hung.
:func:`check_bind` binds the address and port first in this thread and raises a one-line
``ValueError`` (the command line turns it into exit status 2); :func:`start_viser` then
starts viser on exactly that port, with the websocket's message limit of
:data:`app.server.guard.MAX_MESSAGE_BYTES`, and refuses a port viser moved anyway (taken
in between). :func:`check_memory` refuses a ``--rerun-memory`` above the machine's RAM.
"""

from __future__ import annotations

import contextlib
import ipaddress
import os
import re
import socket

import websockets.asyncio.server as wss

_UNITS = {"b": 1, "kb": 10**3, "mb": 10**6, "gb": 10**9, "tb": 10**12,
          "kib": 2**10, "mib": 2**20, "gib": 2**30, "tib": 2**40}


def is_loopback(host: str) -> bool:
    """True for addresses only this machine reaches (127.0.0.0/8, ::1, localhost)."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def check_bind(host: str, port) -> None:
    """Bind ``host:port`` (every address ``host`` resolves to) and let go, or raise a
    one-line ``ValueError`` naming the problem."""
    if isinstance(port, bool) or not isinstance(port, int) or not 0 <= port <= 65535:
        raise ValueError(f"--port {port!r} is not a TCP port (0..65535)")
    if not isinstance(host, str) or not host or len(host) > 255:
        raise ValueError(f"--host {str(host)[:80]!r} is not an address")
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM, flags=socket.AI_PASSIVE)
    except (socket.gaierror, UnicodeError) as exc:
        raise ValueError(f"--host {host}: cannot resolve it ({exc})") from None
    for family, kind, proto, _, addr in infos:
        with socket.socket(family, kind, proto) as s:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as asyncio's server does
            if family == socket.AF_INET6:
                s.setsockopt(socket.IPPROTO_IPV6, socket.IPV6_V6ONLY, 1)
            try:
                s.bind(addr)
            except OSError as exc:
                why = exc.strerror or str(exc)
                if exc.errno in (98, 48, 10048):  # EADDRINUSE on Linux, macOS, Windows
                    why = "the port is in use (no other port is tried)"
                elif exc.errno in (99, 49, 10049):  # EADDRNOTAVAIL
                    why = "not an address of this machine"
                raise ValueError(f"--host {host} --port {port}: cannot bind {addr[0]}: "
                                 f"{why}") from None


@contextlib.contextmanager
def websocket_limits(max_size: int):
    """While viser starts its websocket server: ``max_size`` per client message (viser
    asks for 50 MiB). viser's move to the next port is caught after the start
    (:func:`start_viser`), not here: an exception in its thread would leave it waiting."""
    original = wss.serve

    class serve(original):  # type: ignore[misc, valid-type]
        def __init__(self, *args, **kwargs):
            kwargs["max_size"] = max_size
            super().__init__(*args, **kwargs)

    wss.serve = serve
    try:
        yield
    finally:
        wss.serve = original


def start_viser(host: str, port: int, max_size: int):
    """``viser.ViserServer`` on exactly ``host:port`` (checked first with
    :func:`check_bind`; a port viser moved to anyway is refused), its client messages
    limited to ``max_size`` bytes."""
    import viser

    check_bind(host, port)
    with websocket_limits(max_size):
        server = viser.ViserServer(host=host, port=port, verbose=False)
    if port and server.get_port() != port:
        server.stop()
        raise ValueError(f"--port {port}: taken while starting; not moving to another port")
    return server


def machine_memory() -> int | None:
    """The machine's RAM [bytes] (None where the OS does not say)."""
    try:
        return int(os.sysconf("SC_PAGE_SIZE")) * int(os.sysconf("SC_PHYS_PAGES"))
    except (AttributeError, ValueError, OSError):
        return None


def check_memory(limit: str) -> None:
    """Refuse a ``--rerun-memory`` (as :func:`app.traces.parse_memory_limit` spells it)
    larger than the machine's RAM."""
    m = re.fullmatch(r"([0-9.]+)([A-Za-z%]+)", limit)
    total = machine_memory()
    if m is None or total is None or m.group(2) == "%":
        return
    size = float(m.group(1)) * _UNITS.get(m.group(2).lower(), 1)
    if size > total:
        raise ValueError(f"--rerun-memory {limit} is more than this machine's "
                         f"{total / 2**30:.1f} GiB of RAM")
