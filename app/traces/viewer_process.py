"""Ports and the rerun viewer's processes, for :class:`app.traces.live.LiveStream`.

* ports: :func:`free_port` (also the one the bench and the browser tests use), whether one is
  free or answers, the host part of a URL and the viewer's link (:func:`viewer_url`);
* the web viewer's server (``rerun --serve-web``, :func:`start_web_viewer_cli`) and the wait
  until it answers (:func:`wait_http`);
* the native viewer (``rerun --port``, :func:`spawn_viewer`), detached;
* stopping a child (:func:`stop_process`) and the tail of its log (:func:`_log_tail`).

Every child runs with analytics off (:mod:`app.traces.no_analytics`).
"""

from __future__ import annotations

import contextlib
import os
import re
import signal
import socket
import subprocess
import tempfile
import time
import urllib.parse
import urllib.request

from app.traces.common import RerunUnavailableError, rerun_binary
from app.traces.no_analytics import analytics_off_env


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port that is free on ``host`` right now."""
    with contextlib.closing(socket.socket(socket.AF_INET, socket.SOCK_STREAM)) as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def port_is_free(host: str, port: int) -> bool:
    with contextlib.closing(socket.socket(socket.AF_INET, socket.SOCK_STREAM)) as s:
        try:
            s.bind((host, port))
        except OSError:
            return False
    return True


def viewer_url(web_host: str, web_port: int, grpc_url: str) -> str:
    """Link that opens rerun's web viewer connected to ``grpc_url``.

    Same form rerun prints itself: ``http://127.0.0.1:9090?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A9876%2Fproxy``.
    """
    return f"http://{web_host}:{web_port}?url={urllib.parse.quote(grpc_url, safe='')}"


def start_web_viewer_cli(host: str, web_port: int, grpc_url: str):
    """Start ``rerun --serve-web`` on ``host:web_port`` connected to ``grpc_url``.

    Returns ``(process, log_file)``: its stderr goes to ``log_file`` (a temporary file, not a
    pipe: a full pipe would block the viewer). The caller stops it and closes the file.
    """
    exe = rerun_binary()
    web_log = tempfile.TemporaryFile()
    if exe is None:
        web_log.close()
        raise RerunUnavailableError(
            "--rerun serve: the 'rerun' binary of rerun-sdk was not found; "
            "use web_server='inprocess' or --rerun save:FILE.rrd"
        )
    try:
        proc = subprocess.Popen(
            [
                exe,
                "--serve-web",
                "--bind",
                host,
                "--web-viewer-port",
                str(web_port),
                grpc_url,
            ],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=web_log,  # a file, not a pipe: a full pipe would block the viewer
            env=analytics_off_env(),  # no phone-home (app/traces/no_analytics.py)
        )
    except BaseException:
        web_log.close()
        raise
    return proc, web_log


def spawn_viewer(grpc_port: int, memory_limit: str, timeout: float) -> None:
    """Start the native viewer (the ``rerun`` binary of rerun-sdk) listening on ``grpc_port``.

    Not ``rr.spawn``: that one looks for ``rerun`` on PATH only (absent when the venv is not
    activated) and cannot tell a viewer that died at once (no window) from one that runs.
    The viewer is detached, as ``rr.spawn`` does: it stays open when the server stops.
    """
    exe = rerun_binary()
    if exe is None:
        raise RerunUnavailableError("--rerun spawn: the 'rerun' viewer binary was not found")
    log_file = tempfile.TemporaryFile()
    try:
        proc = subprocess.Popen(
            [
                exe,
                "--port",
                str(grpc_port),
                "--bind",
                "127.0.0.1",
                "--server-memory-limit",
                memory_limit,
                "--hide-welcome-screen",
            ],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=log_file,
            # what rr.spawn sets, and analytics off (app/traces/no_analytics.py)
            env=analytics_off_env(dict(os.environ, RERUN_APP_ONLY="true")),
            start_new_session=True,
        )
        deadline = time.monotonic() + timeout
        listening_since = None
        while True:
            if proc.poll() is not None:
                raise RerunUnavailableError(
                    f"--rerun spawn: the viewer exited (code {proc.returncode}): "
                    f"{_log_tail(log_file)}"
                )
            now = time.monotonic()
            if listening_since is None and port_answers("127.0.0.1", grpc_port):
                listening_since = now
            # it listens before it opens its window, so give a failing window time to fail
            if listening_since is not None and now - listening_since > 1.5:
                return
            if now > deadline:
                stop_process(proc)
                raise RerunUnavailableError(
                    f"--rerun spawn: the viewer did not listen on port {grpc_port} "
                    f"within {timeout:.0f} s"
                )
            time.sleep(0.05)
    finally:
        log_file.close()


def wait_http(url: str, timeout: float, proc: subprocess.Popen | None = None,
              log_file=None) -> None:
    """Wait until ``url`` answers 200 (the web viewer's server ``proc``, whose stderr is in
    ``log_file``, is up), or raise :class:`RerunUnavailableError` (it exited, or timed out)."""
    deadline = time.monotonic() + timeout
    while True:
        if proc is not None and proc.poll() is not None:
            raise RerunUnavailableError(
                f"--rerun serve: the web viewer exited "
                f"(code {proc.returncode}): {_log_tail(log_file)}"
            )
        try:
            with urllib.request.urlopen(url, timeout=1.0) as resp:
                if resp.status == 200:
                    return
        except OSError:
            pass
        if time.monotonic() > deadline:
            raise RerunUnavailableError(
                f"--rerun serve: the web viewer did not answer at {url} within {timeout:.0f} s"
            )
        time.sleep(0.05)


def _log_tail(log_file) -> str:
    """The last error lines of a rerun binary's stderr (else its last lines but INFO ones)."""
    log_file.seek(0)
    err = log_file.read().decode(errors="replace")
    lines = [re.sub(r"\x1b\[[0-9;]*m", "", ln).strip() for ln in err.splitlines()]
    lines = [ln for ln in lines if ln and " INFO " not in ln]
    errors = [ln for ln in lines if re.search(r"error|panicked|failed", ln, re.IGNORECASE)]
    return " | ".join((errors or lines)[-3:]) or "no message"


def port_answers(host: str, port: int) -> bool:
    """True if something accepts TCP connections on ``host:port``."""
    try:
        with socket.create_connection((host, port), timeout=0.5):
            return True
    except OSError:
        return False


def stop_process(proc: subprocess.Popen, sig: int = signal.SIGTERM, timeout: float = 5.0) -> None:
    """Send ``sig`` to ``proc`` if it still runs; kill it if it has not exited ``timeout``
    seconds later (the rerun viewers here, the soaked server, the tests' servers)."""
    if proc.poll() is None:
        proc.send_signal(sig)
        try:
            proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=timeout)


def host_for_url(host: str) -> str:
    """Host part for a URL (0.0.0.0 / :: -> 127.0.0.1; IPv6 in brackets)."""
    if host in ("0.0.0.0", "::", ""):
        return "127.0.0.1"
    return f"[{host}]" if ":" in host else host
