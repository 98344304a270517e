"""app/traces/: .rrd files of traces, the live stream's modes, and the --rerun flag."""

from __future__ import annotations

import signal
import socket
import subprocess
import time
import urllib.parse
import urllib.request

import numpy as np
import pytest
import rerun as rr

from app import traces as R
from app.bench import traces as bench_traces
from app.run.loop import Trace
from app.server.app import make_live
from app.traces import live
from app.traces.viewer_process import stop_process
from controllers import LABELS

SIGNALS = ("tau", "f", "f_d", "p", "p_d", "sigma", "saturated")


def make_trace(name: str, n: int, dof: int, seed: int, dt: float = 1e-3, t0: float = 0.0) -> Trace:
    """A trace with distinct random values per signal, lane and joint (saturated boolean)."""
    rng = np.random.default_rng(seed)
    data = {s: rng.standard_normal((n, dof)) for s in ("p", "p_d", "tau", "f", "f_d", "sigma")}
    return Trace(name=name, t=t0 + np.arange(n) * dt, saturated=rng.random((n, dof)) > 0.5, **data)


def view_contents(path) -> list[list[str]]:
    """Entity queries of every view in the blueprint stored in an .rrd file."""
    reader = rr.chunk.RrdReader(str(path))
    out = []
    for store in reader.blueprints():
        for chunk in reader.stream(store=store).to_chunks():
            batch = chunk.to_record_batch()
            if "ViewContents:query" in batch.schema.names:
                out.extend(batch.column("ViewContents:query").to_pylist())
    return out


def time_panel_timeline(path) -> list:
    """The timeline the stored blueprint's time panel selects."""
    reader = rr.chunk.RrdReader(str(path))
    for chunk in reader.stream(store=reader.blueprints()[0]).to_chunks():
        batch = chunk.to_record_batch()
        if "TimePanelBlueprint:timeline" in batch.schema.names:
            return batch.column("TimePanelBlueprint:timeline").to_pylist()
    return []


def late_viewer_recording(grpc_url: str, out) -> None:
    """Save what a viewer connecting now to ``grpc_url`` receives: the shipped ``rerun`` binary
    as the late client (on its own local port), stopped once its file has stopped growing."""
    exe = R.common.rerun_binary()
    assert exe, "the rerun binary of rerun-sdk is missing"
    args = [exe, grpc_url, "--save", str(out), "--bind", "127.0.0.1", "--port", str(R.free_port())]
    proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        size, still = -1, 0
        for _ in range(300):  # bounded: at most 30 s
            time.sleep(0.1)
            new = out.stat().st_size if out.exists() else -1
            still = still + 1 if new == size and new > 0 else 0
            size = new
            if still >= 10:
                break
    finally:
        stop_process(proc, signal.SIGINT, timeout=10.0)


def listening_addresses(port: int) -> set[str]:
    """Local addresses (hex, as in /proc/net/tcp) listening on ``port``."""
    found = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        try:
            lines = open(table).read().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            local, state = line.split()[1], line.split()[3]
            addr, p = local.split(":")
            if state == "0A" and int(p, 16) == port:
                found.add(addr)
    return found


# ---------------------------------------------------------------------------- saved traces


def test_save_traces_round_trip(tmp_path):
    n, dof = 257, 2
    traces = [make_trace("PSMC2+AFF", n, dof, 0), make_trace("PSMC+AFF", n, dof, 1),
              make_trace("SPID+AFF", n, dof, 2)]
    traces[1].extra["tool"] = np.arange(3 * n, dtype=float).reshape(n, 3)
    traces[1].extra["label"] = "not a series"
    path = R.save_traces_rrd(traces, tmp_path / "sub" / "run.rrd", joint_names=["base", "elbow"],
                             extra={"hand": np.linspace(0, 1, n)})
    assert path.is_file()
    data = R.read_rrd_scalars(path)
    lanes = {"PSMC2+AFF": "psmc2_aff", "PSMC+AFF": "psmc_aff", "SPID+AFF": "spid_aff"}
    expected = {f"/{k}/{j}/{s}" for k in lanes.values() for j in ("base", "elbow") for s in SIGNALS}
    expected |= {"/psmc_aff/extra/tool/0", "/psmc_aff/extra/tool/1", "/psmc_aff/extra/tool/2",
                 "/extra/hand"}
    assert set(data) == expected
    for tr in traces:
        key = lanes[tr.name]
        for s in SIGNALS:
            for j, joint in enumerate(("base", "elbow")):
                t, v = data[f"/{key}/{joint}/{s}"]
                assert len(t) == n
                np.testing.assert_allclose(t, tr.t, atol=1e-9)
                np.testing.assert_array_equal(v, getattr(tr, s)[:, j].astype(float))
    np.testing.assert_array_equal(data["/psmc_aff/extra/tool/2"][1], traces[1].extra["tool"][:, 2])
    np.testing.assert_allclose(data["/extra/hand"][1], np.linspace(0, 1, n))


def test_saved_file_has_step_timeline_and_overlaying_blueprint(tmp_path):
    n = 40
    traces = [make_trace("psmc2+aff", n, 1, 0), make_trace("psmc+aff", n, 1, 1)]
    path = R.save_traces_rrd(traces, tmp_path / "one.rrd")
    steps = R.read_rrd_scalars(path, timeline="step")
    t_step, _ = steps["/psmc2_aff/j1/tau"]
    np.testing.assert_array_equal(t_step, np.arange(n))
    contents = view_contents(path)
    assert ["/psmc2_aff/j1/tau", "/psmc_aff/j1/tau"] in contents
    forces = ["/psmc2_aff/j1/f", "/psmc_aff/j1/f", "/psmc2_aff/j1/f_d", "/psmc_aff/j1/f_d"]
    assert forces in contents
    assert len(contents) == len(R.VIEWS)  # one joint: one view per signal group
    assert time_panel_timeline(path) == [["time"]]  # not rerun's log_time


def test_blueprint_has_one_group_of_views_per_joint(tmp_path):
    traces = [make_trace("a", 10, 6, 0), make_trace("b", 10, 6, 1), make_trace("c", 10, 6, 2)]
    path = R.save_traces_rrd(traces, tmp_path / "arm.rrd")
    contents = view_contents(path)
    assert len(contents) == 6 * len(R.VIEWS)
    assert ["/a/j4/tau", "/b/j4/tau", "/c/j4/tau"] in contents


def test_save_rejects_bad_input(tmp_path):
    with pytest.raises(ValueError, match="no traces"):
        R.save_traces_rrd([], tmp_path / "x.rrd")
    with pytest.raises(ValueError, match="both map to entity /psmc2_aff"):
        R.save_traces_rrd([make_trace("PSMC2+AFF", 5, 1, 0), make_trace("psmc2 aff", 5, 1, 1)],
                          tmp_path / "x.rrd")
    with pytest.raises(ValueError, match="joint_names: 1 names for 2 joints"):
        R.save_traces_rrd([make_trace("a", 5, 2, 0)], tmp_path / "x.rrd", joint_names=["q1"])
    with pytest.raises(ValueError, match="different numbers of joints"):
        R.save_traces_rrd([make_trace("a", 5, 2, 0), make_trace("b", 5, 1, 0)], tmp_path / "x.rrd")


def test_lane_and_joint_keys():
    assert R.lane_key("PSMC2+AFF") == "psmc2_aff"
    assert R.lane_key(" SPID ") == "spid"
    assert R.joint_keys(3) == ["j1", "j2", "j3"]
    assert R.joint_keys(2, ["shoulder_pan_joint", "elbow joint"]) == ["shoulder_pan_joint",
                                                                      "elbow_joint"]
    with pytest.raises(ValueError, match="no letters or digits"):
        R.lane_key("++")


# ---------------------------------------------------------------------------- --rerun flag


@pytest.mark.parametrize("text, mode, path", [
    ("serve", "serve", None), ("SPAWN", "spawn", None), ("off", "off", None),
    ("save:run.rrd", "save", "run.rrd"), ("save run.rrd", "save", "run.rrd"),
    ("save=out/a.RRD", "save", "out/a.RRD"),
])
def test_parse_rerun_mode(text, mode, path):
    parsed = R.parse_rerun_mode(text)
    assert parsed.mode == mode
    assert (None if parsed.path is None else str(parsed.path)) == path


@pytest.mark.parametrize("text, message", [
    ("", "empty"), ("web", "unknown mode 'web'"), ("save", "save needs a file"),
    ("save:run.txt", "must end in .rrd"),
])
def test_parse_rerun_mode_rejects(text, message):
    with pytest.raises(R.RerunModeError, match=message) as err:
        R.parse_rerun_mode(text)
    assert "allowed: serve, spawn, save:FILE.rrd, off" in str(err.value)
    assert isinstance(err.value, ValueError)


# ---------------------------------------------------------------------------- live stream


def blocks_of(trace: Trace, size: int):
    for k in range(0, len(trace.t), size):
        sl = slice(k, k + size)
        yield trace.t[sl], {s: getattr(trace, s)[sl] for s in SIGNALS}


def test_off_is_a_no_op(tmp_path):
    stream = R.LiveStream("off", lanes=["PSMC2+AFF"], joint_names=["j"])
    assert not stream.enabled and stream.viewer_url is None and stream.grpc_url is None
    tr = make_trace("PSMC2+AFF", 20, 1, 0)
    stream.log_block("PSMC2+AFF", tr.t, {s: getattr(tr, s) for s in SIGNALS})
    stream.log_block("no such lane", tr.t, {})  # not validated when off: nothing is done at all
    assert stream.flush()
    stream.close()
    assert stream.stats.blocks_in == 0 and stream.stats.samples_sent == 0
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("threaded", [False, True])
def test_save_mode_writes_every_logged_block(tmp_path, threaded):
    lanes = ["PSMC2+AFF", "PSMC+AFF", "SPID+AFF"]
    traces = [make_trace(name, 600, 6, i) for i, name in enumerate(lanes)]
    path = tmp_path / "live.rrd"
    stream = R.LiveStream(f"save:{path}", lanes=lanes, dof=6, threaded=threaded,
                          send_interval_s=0.01)
    for chunks in zip(*(blocks_of(tr, 75) for tr in traces)):
        for name, (t, sig) in zip(lanes, chunks):
            stream.log_block(name, t, sig)
    assert stream.flush(timeout=20)
    stats = stream.stats
    stream.close()
    assert stats.blocks_in == 3 * 8 and stats.blocks_sent == 3 * 8
    assert stats.samples_sent == 3 * 600 and stats.errors == 0 and stats.dropped_blocks == 0
    data = R.read_rrd_scalars(path)
    assert len(data) == 3 * 6 * 7
    for tr in traces:
        key = R.lane_key(tr.name)
        for s in SIGNALS:
            for j in range(6):
                t, v = data[f"/{key}/j{j + 1}/{s}"]
                np.testing.assert_allclose(t, tr.t, atol=1e-9)
                np.testing.assert_array_equal(v, getattr(tr, s)[:, j].astype(float))
    assert ["/psmc2_aff/j6/tau", "/psmc_aff/j6/tau", "/spid_aff/j6/tau"] in view_contents(path)


def test_live_batches_carry_the_same_component_as_send_columns(tmp_path):
    saved = R.save_traces_rrd([make_trace("a", 10, 1, 0)], tmp_path / "saved.rrd")
    live_path = tmp_path / "live.rrd"
    with R.LiveStream(f"save:{live_path}", lanes=["a"], threaded=False) as stream:
        tr = make_trace("a", 10, 1, 0)
        stream.log_block("a", tr.t, {s: getattr(tr, s) for s in SIGNALS})

    def descriptor(path):
        for chunk in rr.chunk.RrdReader(str(path)).stream().to_chunks():
            if chunk.entity_path == "/a/j1/tau" and not chunk.is_static:
                field = chunk.to_record_batch().schema.field("Scalars:scalars")
                meta = {k.decode(): v.decode() for k, v in field.metadata.items()}
                return str(field.type), {k: meta[k] for k in ("rerun:archetype", "rerun:component",
                                                              "rerun:component_type")}
        raise AssertionError(f"no /a/j1/tau chunk in {path}")

    assert descriptor(live_path) == descriptor(saved)


def test_missing_signals_are_gaps_and_1dof_accepts_flat_arrays(tmp_path):
    path = tmp_path / "gaps.rrd"
    with R.LiveStream(f"save:{path}", lanes=["x"], threaded=False) as stream:
        stream.log_block("x", [0.0, 0.001, 0.002], {"tau": np.array([1.0, 2.0, 3.0])})
    data = R.read_rrd_scalars(path)
    np.testing.assert_array_equal(data["/x/j1/tau"][1], [1.0, 2.0, 3.0])
    assert np.isnan(data["/x/j1/f"][1]).all()


def test_log_block_rejects_malformed_input(tmp_path):
    with R.LiveStream(f"save:{tmp_path / 'bad.rrd'}", lanes=["a"], dof=2, threaded=False) as s:
        s.log_block("b", [0.0], {"tau": [[1.0, 2.0]]})  # a lane just removed: skipped, counted
        assert s.stats.errors == 1 and "unknown lane 'b'" in s.stats.last_error
        assert s.stats.blocks_in == 0
        with pytest.raises(ValueError, match=r"tau has shape \(3,\), expected \(3, 2\)"):
            s.log_block("a", [0.0, 1.0, 2.0], {"tau": np.zeros(3)})


def test_log_after_close_does_not_raise(tmp_path):
    path = tmp_path / "closed.rrd"
    stream = R.LiveStream(f"save:{path}", lanes=["a"])
    stream.log_block("a", [0.0, 0.001], {"tau": [[1.0], [2.0]]})
    stream.close()
    before = stream.stats
    stream.log_block("a", [0.002], {"tau": [[3.0]]})
    stream.reset_blueprint(["a", "b"])
    assert stream.flush()
    stream.close()
    assert stream.stats == before and before.samples_sent == 2
    np.testing.assert_array_equal(R.read_rrd_scalars(path)["/a/j1/tau"][1], [1.0, 2.0])


def test_rerun_failures_are_counted_not_raised(tmp_path):
    class Broken:
        def send_record_batch(self, *a, **k):
            raise RuntimeError("viewer went away")

        def send_blueprint(self, *a, **k):
            raise RuntimeError("viewer went away")

        def flush(self, *a, **k):
            raise RuntimeError("viewer went away")

        def disconnect(self):
            raise RuntimeError("viewer went away")

    stream = R.LiveStream(f"save:{tmp_path / 'b.rrd'}", lanes=["a"], threaded=False)
    real, stream._rec = stream._rec, Broken()
    stream.log_block("a", [0.0], {"tau": [[1.0]]})
    stream.log_block("a", [0.001], {"tau": [[1.0]]})
    stream.reset_blueprint(["a"])
    stream.close()
    real.disconnect()
    assert stream.stats.samples_sent == 0
    assert stream.stats.errors >= 4  # two blocks, the blueprint, close's flush/disconnect
    assert stream.stats.last_error == "RuntimeError: viewer went away"


def test_reset_blueprint_switches_lanes_and_joints(tmp_path):
    path = tmp_path / "switch.rrd"
    with R.LiveStream(f"save:{path}", lanes=["psmc2+aff"], threaded=True) as stream:
        stream.log_block("psmc2+aff", [0.0, 0.001], {"p": [[0.1], [0.2]]})
        stream.reset_blueprint(["psmc2+aff", "spid+aff"], joint_names=["q1", "q2"])
        stream.log_block("spid+aff", [0.002], {"p": [[0.3, 0.4]]})
        stream.log_block("psmc+aff", [0.002], {"p": [[9.0, 9.0]]})  # not a lane: skipped
        assert stream.stats.errors == 1
    data = R.read_rrd_scalars(path)
    np.testing.assert_array_equal(data["/psmc2_aff/j1/p"][1], [0.1, 0.2])
    np.testing.assert_array_equal(data["/spid_aff/q2/p"][1], [0.4])
    assert not any(p.startswith("/psmc_aff/") for p in data)
    assert ["/psmc2_aff/q1/tau", "/spid_aff/q1/tau"] in view_contents(path)


def test_backlog_is_bounded(tmp_path):
    stream = R.LiveStream(f"save:{tmp_path / 'bl.rrd'}", lanes=["a"], threaded=True,
                          send_interval_s=60.0, max_backlog_s=0.5)
    try:
        stream._last_send = time.monotonic()  # hold the worker (next send in 60 s): the queue grows
        for k in range(20):
            t = k * 0.1 + np.arange(100) * 1e-3
            stream.log_block("a", t, {"tau": np.zeros((100, 1))})
        assert stream.stats.dropped_blocks == 15  # 5 blocks of 0.099 s fit in 0.5 s
    finally:
        stream.close()
    assert stream.stats.blocks_sent == 5


def test_spawn_without_a_display_says_so(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    with pytest.raises(R.RerunUnavailableError, match="no display"):
        R.LiveStream("spawn", lanes=["a"])


def test_spawn_whose_viewer_cannot_open_a_window_says_why(monkeypatch):
    """The shipped viewer binary is found without PATH, starts, and its own error is shown."""
    monkeypatch.setenv("DISPLAY", ":987")  # no X server there
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setenv("PATH", "/usr/bin:/bin")  # no venv on PATH, as with .venv/bin/psmc-tuner
    with pytest.raises(R.RerunUnavailableError, match="viewer exited .*X server"):
        R.LiveStream("spawn", lanes=["a"])


def test_serve_on_localhost_gives_a_viewer_url_and_closes():
    stream = R.LiveStream("serve", lanes=["PSMC2+AFF", "PSMC+AFF"], dof=1)
    try:
        g, w = stream.grpc_port, stream.web_port
        assert stream.grpc_url == f"rerun+http://127.0.0.1:{g}/proxy"
        assert stream.viewer_url == (f"http://127.0.0.1:{w}?url="
                                     f"rerun%2Bhttp%3A%2F%2F127.0.0.1%3A{g}%2Fproxy")
        query = urllib.parse.urlparse(stream.viewer_url).query
        assert urllib.parse.parse_qs(query)["url"] == [stream.grpc_url]
        with urllib.request.urlopen(f"http://127.0.0.1:{w}/", timeout=5) as page:
            assert page.status == 200 and b"rerun" in page.read().lower()
        assert listening_addresses(g) == {"0100007F"}  # 127.0.0.1 only, not 0.0.0.0
        assert listening_addresses(w) == {"0100007F"}
        tr = make_trace("PSMC+AFF", 100, 1, 0)
        stream.log_block("PSMC+AFF", tr.t, {s: getattr(tr, s) for s in SIGNALS})
        assert stream.flush(timeout=10)
        assert stream.stats.samples_sent == 100 and stream.stats.errors == 0
    finally:
        stream.close()
    for port in (g, w):
        with pytest.raises(OSError):
            socket.create_connection(("127.0.0.1", port), timeout=1).close()
    stream.log_block("PSMC+AFF", [0.0], {})
    assert stream.stats.samples_sent == 100


def test_a_simulation_reset_starts_a_new_run_on_the_timeline(tmp_path):
    path = tmp_path / "reset.rrd"
    t = np.arange(100) * 1e-3
    with R.LiveStream(f"save:{path}", lanes=["a", "b"], threaded=False) as stream:
        for lane in ("a", "b"):
            stream.log_block(lane, t, {"tau": np.full((100, 1), 1.0)})
            stream.log_block(lane, t + 0.1, {"tau": np.full((100, 1), 2.0)})
        for lane in ("a", "b"):  # the simulation restarts at t = 0
            stream.log_block(lane, t, {"tau": np.full((100, 1), 3.0)})
        stream.mark_reset()
        stream.log_block("a", t + 0.1, {"tau": np.full((100, 1), 4.0)})  # explicit reset
    data = R.read_rrd_scalars(path)
    for lane in ("a", "b"):
        times, values = data[f"/{lane}/j1/tau"]
        assert np.all(np.diff(times) > 0)
        run2 = times[values == 3.0]
        np.testing.assert_allclose(run2, 0.199 + R.RESET_GAP_S + t, atol=1e-9)
    times, values = data["/a/j1/tau"]
    np.testing.assert_allclose(times[values == 4.0], 0.199 + 1.099 + R.RESET_GAP_S + t, atol=1e-9)


def test_cost_measurements_run_and_send_everything():
    cost = bench_traces.measure_log_block(lanes=2, dof=3, samples=10, rounds=2)
    assert (cost.lanes, cost.dof, cost.samples) == (2, 3, 10)
    assert cost.send_ms > 0 and cost.caller_ms >= 0
    cpu = bench_traces.measure_live_cpu(
        "save", lanes=1, dof=1, block=50, real_time_factor=50.0, sim_s=0.5
    )
    assert cpu.mode == "save" and cpu.caller_ms_per_round > 0


def test_serve_on_a_taken_port_fails_with_a_clear_message():
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        with pytest.raises(R.RerunUnavailableError, match=f"web_port {port} is already in use"):
            R.LiveStream("serve", lanes=["a"], web_port=port)
        with pytest.raises(R.RerunUnavailableError, match=f"grpc_port {port} is already in use"):
            R.LiveStream("serve", lanes=["a"], grpc_port=port)


def test_servers_that_fail_to_listen_are_reported(monkeypatch):
    monkeypatch.setattr(live, "port_is_free", lambda host, port: True)  # skip the pre-check
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        message = "web viewer exited .*Address already in use"
        with pytest.raises(R.RerunUnavailableError, match=message):
            R.LiveStream("serve", lanes=["a"], web_port=port, startup_timeout_s=10)
        with pytest.raises(R.RerunUnavailableError, match="gRPC server could not start"):
            R.LiveStream("serve", lanes=["a"], grpc_port=port)


@pytest.mark.filterwarnings("ignore:RRD file has no footer")
@pytest.mark.parametrize("limit", ["1MiB", "256MiB"])
def test_the_memory_limit_bounds_what_a_late_viewer_gets(tmp_path, limit):
    """The gRPC server keeps ``server_memory_limit`` of history (``--rerun-memory``): a viewer
    connecting after 20 s of 6 joints at 1 kHz (about 30 MiB) gets all of it under 256 MiB and
    only the newest seconds under 1 MiB, of every signal; the blueprint in both cases."""
    rng = np.random.default_rng(3)
    data = {s: rng.standard_normal((100, 6)) for s in SIGNALS}
    # unthreaded: one chunk per entity and block, as the worker sends in real time (it merges
    # what queued up in 0.2 s); rerun drops whole chunks, oldest first
    stream = R.LiveStream("serve", lanes=["a"], dof=6, server_memory_limit=limit, threaded=False)
    try:
        for r in range(200):
            stream.log_block("a", r * 0.1 + np.arange(100) * 1e-3, data)
        assert stream.flush(timeout=30)
        out = tmp_path / "late.rrd"
        late_viewer_recording(stream.grpc_url, out)
    finally:
        stream.close()
    got = R.read_rrd_scalars(out)
    paths = {R.entity_path("a", f"j{j}", s) for j in range(1, 7) for s in SIGNALS}
    assert set(got) == paths
    first = {t[0] for t, _ in got.values()}
    assert [t[-1] for t, _ in got.values()] == pytest.approx([19.999] * len(paths))
    if limit == "1MiB":
        assert min(first) > 15.0  # the oldest samples were dropped
        assert out.stat().st_size < 2 * 2**20
    else:
        assert first == {0.0} and {len(t) for t, _ in got.values()} == {20_000}
    queries = {q for view in view_contents(out) for q in view}
    assert "/a/j1/tau" in " ".join(queries)


@pytest.mark.parametrize("text, expected", [
    ("256MiB", "256MiB"), ("256mib", "256MiB"), (" 1.5 GiB ", "1.5GiB"), ("500MB", "500MB"),
    ("10%", "10%"), (".5GiB", "0.5GiB"), ("2kb", "2kB"),
])
def test_parse_memory_limit(text, expected):
    assert R.parse_memory_limit(text) == expected


@pytest.mark.parametrize("text, message", [
    ("lots", "is not a size"), ("256M", "is not a size"), ("1000", "is not a size"),
    ("", "is not a size"), ("0MiB", "more than 0"), ("150%", "at most 100%"),
])
def test_parse_memory_limit_rejects(text, message):
    with pytest.raises(R.RerunMemoryError, match=message) as err:
        R.parse_memory_limit(text)
    assert "e.g. 256MiB" in str(err.value)


def test_cli_bad_rerun_memory_is_one_line_even_with_rerun_off():
    import sys
    from pathlib import Path

    out = subprocess.run(
        [sys.executable, "-m", "app", "serve", "--port", str(R.free_port()), "--rerun", "off",
         "--rerun-memory", "lots"],
        cwd=Path(__file__).resolve().parents[1], capture_output=True, text=True, timeout=60,
    )
    assert out.returncode == 2, out
    assert out.stderr.strip().splitlines() == [
        "psmc-tuner: --rerun-memory: 'lots' is not a size (e.g. 256MiB, 1GiB, 500MB or 10% of RAM)"
    ]


def test_serve_hands_rerun_memory_to_the_stream(monkeypatch):
    import types

    seen = {}

    class Recorder:
        def __init__(self, mode, **kwargs):
            seen.update(kwargs, mode=mode)

    monkeypatch.setattr(R, "LiveStream", Recorder)
    preset = types.SimpleNamespace(variant=next(iter(LABELS)))
    live, error = make_live("serve", preset, memory="64MiB")
    assert error is None and seen["mode"] == "serve" and seen["server_memory_limit"] == "64MiB"
    seen.clear()
    make_live("serve", preset)
    assert "server_memory_limit" not in seen  # LiveStream's default, DEFAULT_SERVER_MEMORY
    assert R.DEFAULT_SERVER_MEMORY == "256MiB"
