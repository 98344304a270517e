"""``psmc-tuner serve`` fails fast and clearly (issue 18, part 6), and the rerun viewer
starts with analytics off (part 7).

Each case runs the real command line in a subprocess and expects one line on stderr and
exit status 2, before anything starts (no port moved to, no folder created).
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest
from browser_util import free_port

import app.server.bind as bind
import app.traces.live as live
import app.traces.viewer_process as viewer_process
from app.server.app import serve
from app.server.bind import check_bind, check_memory, is_loopback, machine_memory
from app.traces.common import rerun_binary
from app.traces.no_analytics import analytics_off_env

ROOT = Path(__file__).resolve().parents[1]


def _serve(*args: str, timeout: float = 120.0) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.run([sys.executable, "-m", "app", "serve", "--rerun", "off", *args],
                          capture_output=True, text=True, timeout=timeout, cwd=ROOT, env=env)


def _one_line_exit_2(proc: subprocess.CompletedProcess, *words: str) -> None:
    lines = [x for x in proc.stderr.splitlines() if x.strip()]
    assert proc.returncode == 2, proc.stderr
    assert len(lines) == 1, proc.stderr
    assert "Traceback" not in proc.stderr
    for w in words:
        assert w in lines[0], lines[0]
    assert "web app on" not in proc.stdout


def test_a_port_in_use_is_refused_not_moved():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        _one_line_exit_2(_serve("--port", str(port)), "in use", str(port))


@pytest.mark.parametrize("port", ["70000", "-1"])
def test_a_port_out_of_range_is_refused(port):
    _one_line_exit_2(_serve("--port", port), "not a TCP port")


def test_an_address_not_of_this_machine_is_refused():
    # 192.0.2.1: TEST-NET-1 (RFC 5737), never assigned to a machine
    _one_line_exit_2(_serve("--host", "192.0.2.1", "--port", "0"), "192.0.2.1", "cannot bind")


def test_a_save_path_in_a_missing_folder_is_refused_and_not_created(tmp_path):
    target = tmp_path / "missing" / "dir" / "x.rrd"
    proc = _serve("--port", "0", "--rerun", f"save:{target}")
    _one_line_exit_2(proc, "does not exist")
    assert not (tmp_path / "missing").exists()


def test_rerun_memory_above_the_machine_is_refused():
    ram = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    too_much = f"{int(ram / 2**30) + 1}GiB"
    _one_line_exit_2(_serve("--port", "0", "--rerun-memory", too_much), "RAM")


def test_a_short_token_is_refused():
    _one_line_exit_2(_serve("--port", "0", "--token", "abc"), "--token")


def test_check_bind_and_memory_units():
    """The helpers directly: loopback detection, a free port binds, sizes convert."""
    assert is_loopback("127.0.0.1") and is_loopback("::1") and is_loopback("localhost")
    assert not is_loopback("0.0.0.0") and not is_loopback("192.0.2.1")
    check_bind("127.0.0.1", 0)
    total = machine_memory()
    check_memory(f"{total // 2**20 - 1}MiB")
    with pytest.raises(ValueError, match="RAM"):
        check_memory(f"{total // 2**20 + 1}MiB")
    with pytest.raises(ValueError, match="RAM"):
        check_memory(f"{total // 10**6 + 1}MB")
    check_memory("100%")


# ------------------------------------------------------------------------ analytics off
def test_the_rerun_viewer_is_started_with_analytics_off(tmp_path):
    """``rerun analytics config`` run with the viewer's environment reports analytics
    disabled, and nothing is written under the (empty) home directory."""
    exe = rerun_binary()
    assert exe is not None, "rerun-sdk's rerun binary is missing"
    home = tmp_path / "home"
    home.mkdir()
    env = analytics_off_env({k: v for k, v in os.environ.items()
                             if not k.startswith("XDG_")} | {"HOME": str(home)})
    proc = subprocess.run([exe, "analytics", "config"], capture_output=True, text=True,
                          env=env, timeout=60)
    assert proc.returncode == 0, proc.stderr
    config = json.loads(proc.stdout[proc.stdout.index("{"):])
    assert config["analytics_enabled"] is False
    assert "Welcome to Rerun" not in proc.stdout + proc.stderr
    assert list(home.iterdir()) == []


@pytest.mark.parametrize("mode", ["serve", "spawn"])
def test_both_viewer_children_get_the_analytics_off_environment(mode, monkeypatch):
    """The web viewer's server (``--rerun serve``) and the native viewer (``spawn``) are
    started with analytics_off_env's XDG folders (Popen stopped there: no viewer runs)."""
    seen = []

    def popen(*args, **kwargs):
        seen.append(kwargs.get("env"))
        raise OSError("not started in this test")

    monkeypatch.setattr(viewer_process.subprocess, "Popen", popen)  # where the children start
    monkeypatch.setenv("DISPLAY", ":99")
    with pytest.raises(OSError, match="not started"):
        live.LiveStream(mode, lanes=["a"], dof=1)
    want = analytics_off_env()
    assert len(seen) == 1 and seen[0] is not None
    assert seen[0]["XDG_CONFIG_HOME"] == want["XDG_CONFIG_HOME"]
    assert seen[0]["XDG_DATA_HOME"] == want["XDG_DATA_HOME"]


def test_off_loopback_a_token_is_generated_printed_and_required(monkeypatch, capsys):
    """serve() on an address it takes for non-loopback (patched: binding 0.0.0.0 in a test
    would expose it) generates a token, prints it, and the app's guard requires it."""
    import re

    monkeypatch.setattr(bind, "is_loopback", lambda host: False)
    app = serve(host="127.0.0.1", port=free_port(), rerun="off", block=False)
    try:
        out = capsys.readouterr().out
        m = re.search(r"access token (\S+) ", out)
        assert m, out
        assert app.guard.token == m.group(1) and len(m.group(1)) >= 16
        assert not app.guard.may_edit(0)
    finally:
        app.close()
        app.sim.stop()
        app.server.stop()
