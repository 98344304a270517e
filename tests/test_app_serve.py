"""``python -m app serve`` and the panel's rerun line: the served page answers, a bad preset is
one line, rerun that cannot start or that stops says why."""

from __future__ import annotations

from app_util import Tuner
from browser_util import REPO, FakeViserClient, ServerProcess, free_port, wait_until

from app.server.app import serve


def test_cli_serve_answers_and_a_bad_preset_is_one_line():
    """`python -m app serve --port P --rerun off` serves the page and streams the scene;
    `--preset` naming nothing exits 2 with a one-line message, no traceback."""
    import subprocess
    import sys
    import urllib.request

    with ServerProcess() as srv:
        html = urllib.request.urlopen(srv.url, timeout=10).read().decode()
        assert "<html" in html.lower()
        tab = FakeViserClient(srv.port)
        wait_until(lambda: tab.received_bytes > 100_000, 30,
                   "the arm meshes to stream", on_fail=srv.log_text)
        tab.close()
        wait_until(lambda: f"http://127.0.0.1:{srv.port}/" in srv.log_text(), 20,
                   "the URL to be printed", on_fail=srv.log_text)
    out = subprocess.run([sys.executable, "-m", "app", "serve", "--port", str(free_port()),
                          "--rerun", "off", "--preset", "no-such-preset"], cwd=REPO,
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 2, out
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and "no-such-preset" in lines[0], out.stderr
    assert "Traceback" not in out.stderr


def test_rerun_that_cannot_start_says_why_in_the_panel(monkeypatch):
    """`serve --rerun spawn` where no window can open: the panel's rerun line says rerun is not
    running and why, and the page, the scene and the simulation work as without rerun."""
    import urllib.request

    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    port = free_port()
    app = serve(host="127.0.0.1", port=port, rerun="spawn", block=False)
    try:
        line = app.rerun_link.content
        assert line.startswith("**rerun**: not running") and "no display" in line, line
        assert app.sim.live is None
        html = urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=10).read().decode()
        assert "<html" in html.lower()
        tab = FakeViserClient(port)
        wait_until(lambda: tab.received_bytes > 100_000, 30, "the arm meshes to stream")
        tab.close()
        t0 = app.sim.t
        wait_until(lambda: app.sim.t > t0 + 0.05, 30, "the simulation to advance")
    finally:
        app.close()
        app.sim.stop()
        app.server.stop()


def test_rerun_that_stops_while_serving_says_why_in_the_panel():
    """A stream that fails later (a viewer process killed, a full disk) is dropped by the
    simulation, and the display loop turns the panel's link into the reason."""

    class FailingStream:
        mode, viewer_url, path = "serve", "http://127.0.0.1:9/?url=x", None

        def log_block(self, lane_name, t, signals):
            raise RuntimeError("the gRPC server is gone")

        def reset_blueprint(self, lanes, joint_names=None, dof=None):
            pass

    tuner = Tuner()
    try:
        tuner.sim.live = FailingStream()
        tuner.app.sync_rerun_line()
        assert "open the viewer" in tuner.app.rerun_link.content
        tuner.sim.advance(0.5)
        assert tuner.sim.live is None
        wait_until(lambda: "not running" in tuner.app.rerun_link.content, 20,
                   "the rerun line to change")
        assert "the gRPC server is gone" in tuner.app.rerun_link.content
    finally:
        tuner.close()
