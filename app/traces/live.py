"""The server's live rerun stream (:class:`LiveStream`): serve, spawn, save:FILE or off."""

from __future__ import annotations

import contextlib
import logging
import os
import time
import uuid
import weakref
from typing import Mapping, Sequence

import numpy as np

from app.traces.blueprint import log_styles, make_blueprint
from app.traces.common import (
    DEFAULT_SERVER_MEMORY,
    SIGNALS,
    RerunUnavailableError,
    entity_path,
    joint_keys,
    lane_keys,
    parse_memory_limit,
    parse_rerun_mode,
)
from app.traces.log_queue import Block, BlockQueue, LiveStats
from app.traces.viewer_process import (
    free_port,
    host_for_url,
    port_is_free,
    spawn_viewer,
    start_web_viewer_cli,
    stop_process,
    viewer_url,
    wait_http,
)

log = logging.getLogger(__name__)

__all__ = ["RESET_GAP_S", "LiveStats", "LiveStream", "free_port", "viewer_url"]

#: Gap [s] left on the live ``time`` timeline between a run and the next one after a reset.
RESET_GAP_S = 1.0


class LiveStream(BlockQueue):
    """The server's rerun sink: ``serve`` (gRPC + web viewer), ``spawn``, ``save:FILE`` or ``off``.

    ``log_block`` is called from the simulation loop with the newest samples of one lane; it copies
    them and returns (microseconds). A worker thread merges what is queued per lane and sends one
    Arrow record batch per lane. Nothing raised by rerun (a closed viewer, a gone file) reaches the
    caller: such errors are counted in :attr:`stats`. Wrongly shaped arrays are the caller's bug
    and raise ``ValueError``; ``lanes`` must be non-empty and path-safe-distinct (``ValueError``).

    ``host`` is the bind address of both servers (127.0.0.1 by default, docs/design.md). When the
    user binds another interface (``--host``), pass ``public_host`` (the name browsers use to reach
    this machine): it goes into :attr:`viewer_url` and the gRPC server's CORS allow-list.

    In ``serve`` mode the gRPC server is a ``rr.GrpcServerSink`` bound to ``host`` (the same server
    ``rr.serve_grpc`` starts, which cannot choose its bind address), and the web viewer is served by
    the ``rerun`` CLI shipped with rerun-sdk (``rerun --serve-web --bind HOST --web-viewer-port W
    GRPC_URL``), because ``rr.serve_web_viewer`` always binds 0.0.0.0 and cannot be stopped. Pass
    ``web_server="inprocess"`` to use ``rr.serve_web_viewer`` anyway.

    ``server_memory_limit`` (``--rerun-memory``, :data:`DEFAULT_SERVER_MEMORY`) bounds what the
    gRPC server keeps for viewers that connect late (in ``spawn`` mode, the viewer's own server):
    beyond it rerun drops the oldest samples, never the blueprint or the legend styles. A viewer
    connected all along keeps what it received, within its own memory limit.

    Attributes:
        mode: ``serve``, ``spawn``, ``save`` or ``off``.
        viewer_url: link to show in the panel (``serve``), else None.
        grpc_url: ``rerun+http://HOST:PORT/proxy`` (``serve`` and ``spawn``), else None.
        path: the .rrd file (``save``), else None.
    """

    def __init__(
        self,
        mode: str = "serve",
        app_id: str = "psmc-tuner",
        lanes: Sequence[str] = ("PSMC2+AFF",),
        joint_names: Sequence[str] | None = None,
        grpc_port: int | None = None,
        web_port: int | None = None,
        *,
        dof: int | None = None,
        host: str = "127.0.0.1",
        public_host: str | None = None,
        window_s: float = 10.0,
        web_server: str = "cli",
        threaded: bool = True,
        send_interval_s: float = 0.2,
        max_backlog_s: float = 30.0,
        server_memory_limit: str = DEFAULT_SERVER_MEMORY,
        startup_timeout_s: float = 20.0,
    ) -> None:
        parsed = parse_rerun_mode(mode) if isinstance(mode, str) else mode
        BlockQueue.__init__(self, threaded=threaded, send_interval_s=send_interval_s,
                            max_backlog_s=max_backlog_s)
        server_memory_limit = parse_memory_limit(server_memory_limit)
        self.mode, self.path = parsed.mode, parsed.path
        self.app_id = app_id
        self.viewer_url: str | None = None
        self.grpc_url: str | None = None
        self.web_port: int | None = None
        self.grpc_port: int | None = None
        self._host = host
        self._public_host = public_host
        self._window_s = window_s
        self._rec = None
        self._web_proc = None
        self._web_log = None
        self._schemas: dict[tuple[str, tuple[str, ...]], object] = {}
        self._time_offset = 0.0  # [s] added to incoming t; grows at each simulation reset
        self._last_t: dict[str, float] = {}  # newest stream time logged per lane key
        self._new_run = False
        self._set_lanes(lanes, joint_names, dof)
        if self.mode == "off":
            return
        try:
            self._open(grpc_port, web_port, web_server, server_memory_limit, startup_timeout_s)
        except BaseException:
            self.close()
            raise
        self._start_worker("rerun-live")

    # -- set-up ---------------------------------------------------------------------------

    def _set_lanes(self, lanes, joint_names, dof) -> None:
        lanes = list(lanes)
        if not lanes:
            raise ValueError("LiveStream: lanes must name at least one lane")
        if dof is None:
            dof = len(joint_names) if joint_names is not None else 1
        joints = joint_keys(dof, joint_names)
        # One tuple, swapped atomically, so log_block on the simulation thread never sees the
        # lanes of one layout with the joints of another while reset_blueprint runs elsewhere.
        self._layout = (dict(zip(lanes, lane_keys(lanes))), tuple(joints), dof)
        self.lanes, self.joints, self.dof = lanes, joints, dof

    def _blueprint(self):
        return make_blueprint(self.lanes, self.joints, window_s=self._window_s)

    def _open(self, grpc_port, web_port, web_server, memory_limit, timeout) -> None:
        import rerun as rr

        rec = rr.RecordingStream(self.app_id, recording_id=uuid.uuid4())
        self._rec = rec
        if self.mode == "save":
            assert self.path is not None
            rec.save(self.path, default_blueprint=self._blueprint())
        elif self.mode == "serve":
            for port, what in ((grpc_port, "grpc_port"), (web_port, "web_port")):
                if port is not None and not port_is_free(self._host, port):
                    raise RerunUnavailableError(
                        f"--rerun serve: {what} {port} is already in use on {self._host}"
                    )
            self.grpc_port = grpc_port or free_port(self._host)
            self.web_port = web_port or free_port(self._host)
            url_host = self._public_host or host_for_url(self._host)
            cors = [f"http://{url_host}:{self.web_port}"] if self._public_host else None
            sink = rr.GrpcServerSink(
                bind_ip=self._host,
                port=self.grpc_port,
                server_memory_limit=memory_limit,
                cors_allow_origin=cors,
            )
            try:  # set_sinks raises when the port is taken (rerun-sdk >= 0.46 binds at once)
                rec.set_sinks(sink, default_blueprint=self._blueprint())
                rec.flush(timeout_sec=5.0)
            except Exception as exc:
                raise RerunUnavailableError(
                    f"--rerun serve: the gRPC server could not start on "
                    f"{self._host}:{self.grpc_port}: {exc}"
                ) from exc
            self.grpc_url = f"rerun+http://{url_host}:{self.grpc_port}/proxy"
            self._start_web_viewer(web_server, timeout)
            self.viewer_url = viewer_url(url_host, self.web_port, self.grpc_url)
        elif self.mode == "spawn":
            if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
                raise RerunUnavailableError(
                    "--rerun spawn: no display here (DISPLAY/WAYLAND_DISPLAY unset), so the native "
                    "rerun viewer cannot open; use --rerun serve (web viewer) or save:FILE.rrd"
                )
            self.grpc_port = grpc_port or free_port("127.0.0.1")
            spawn_viewer(self.grpc_port, memory_limit, timeout)
            self.grpc_url = f"rerun+http://127.0.0.1:{self.grpc_port}/proxy"
            rec.connect_grpc(self.grpc_url, default_blueprint=self._blueprint())
        rec.send_blueprint(self._blueprint())
        log_styles(rec, self.lanes, self.joints)

    def _start_web_viewer(self, web_server: str, timeout: float) -> None:
        import rerun as rr

        if web_server == "inprocess":
            log.warning("rr.serve_web_viewer binds all interfaces (0.0.0.0:%s)", self.web_port)
            rr.serve_web_viewer(
                web_port=self.web_port, open_browser=False, connect_to=self.grpc_url
            )
        elif web_server == "cli":
            self._web_proc, self._web_log = start_web_viewer_cli(
                self._host, self.web_port, self.grpc_url)
            # Stop the viewer server when this process exits without close() (Ctrl-C, errors).
            self._web_finalizer = weakref.finalize(self, stop_process, self._web_proc)
        else:
            raise ValueError(f"web_server: {web_server!r} (allowed: 'cli', 'inprocess')")
        wait_http(f"http://{host_for_url(self._host)}:{self.web_port}/", timeout, self._web_proc,
                  self._web_log)

    # -- public API -----------------------------------------------------------------------

    @property
    def enabled(self) -> bool:
        """False for ``off`` and after :meth:`close`."""
        return self.mode != "off" and not self._closed

    def reset_blueprint(
        self, lanes: Sequence[str], joint_names: Sequence[str] | None = None, dof: int | None = None
    ) -> None:
        """Switch to new lanes (compare on/off, other robot): new blueprint and legend styles.

        Blocks already queued are sent first. Never raises for transport errors.
        """
        if dof is None and joint_names is None:
            dof = self.dof
        self.flush()
        with self._lock:
            self._set_lanes(lanes, joint_names, dof)
            self._new_run = True
        if not self.enabled:
            return
        self._guard(
            lambda: (
                self._rec.send_blueprint(self._blueprint()),
                log_styles(self._rec, self.lanes, self.joints),
            )
        )

    def mark_reset(self) -> None:
        """The simulation restarts: the next block begins a new run on the ``time`` timeline."""
        self._new_run = True

    def log_block(self, lane_name: str, t, signals: Mapping[str, np.ndarray]) -> None:
        """Queue the newest samples of one lane.

        Args:
            lane_name: one of ``lanes``.
            t: sample times [s], shape ``(n,)``, increasing; a block starting before the lane's
                previous one means the simulation was reset (see :meth:`_stream_time`).
            signals: arrays ``(n, dof)`` (or ``(n,)`` when dof = 1) for each name in :data:`SIGNALS`
                (``StepSample``/``Trace`` field names; ``saturated`` may be boolean). Missing ones
                are logged as NaN (a gap in the plot).

        A lane that is not (or no longer) in ``lanes`` is skipped and counted in ``stats.errors``:
        that can happen for one block while the server switches lanes with ``reset_blueprint``.

        Raises:
            ValueError: wrongly shaped arrays (a bug in the caller; never for rerun errors).
        """
        if not self.enabled:
            return
        keys, joints, dof = self._layout
        if lane_name not in keys:
            self._count_error(f"log_block: unknown lane {lane_name!r} (lanes: {list(keys)})")
            return
        t = np.array(t, dtype=float, copy=True).reshape(-1)
        n = t.shape[0]
        if n == 0:
            return
        data = np.full((n, len(SIGNALS), dof), np.nan)
        for i, name in enumerate(SIGNALS):
            if name not in signals:
                continue
            a = np.asarray(signals[name], dtype=float)
            if a.shape not in ((n, dof),) + (((n,),) if dof == 1 else ()):
                raise ValueError(f"log_block: {name} has shape {a.shape}, expected ({n}, {dof})")
            data[:, i, :] = a.reshape(n, dof)
        key = keys[lane_name]
        t = self._stream_time(key, t)
        self._enqueue(Block(key, joints, t, data))

    def _stream_time(self, key: str, t: np.ndarray) -> np.ndarray:
        """Shift ``t`` so the ``time`` timeline never runs backwards.

        When a lane's block starts at or before what was already logged for it (the simulation was
        reset to t = 0), or after :meth:`mark_reset` / :meth:`reset_blueprint`, this and every
        later block of every lane is shifted to start ``RESET_GAP_S`` after the newest sample
        logged so far, so consecutive runs sit side by side instead of drawing over each other.
        """
        tt = t + self._time_offset
        last = self._last_t.get(key)
        if self._last_t and (self._new_run or (last is not None and tt[0] <= last)):
            newest = max(self._last_t.values())
            self._time_offset += newest + RESET_GAP_S - tt[0]
            tt = t + self._time_offset
        self._new_run = False
        self._last_t[key] = float(tt[-1])
        return tt

    def flush(self, timeout: float = 10.0) -> bool:
        """Wait until every queued block has been handed to rerun; True if it finished in time."""
        if not self.enabled:
            return True
        deadline = self._wait_sent(timeout)
        if deadline is None:
            return False
        self._guard(lambda: self._rec.flush(timeout_sec=max(0.0, deadline - time.monotonic())))
        return True

    def close(self) -> None:
        """Send what is queued; stop the worker, the sink (finalises a file) and the web viewer.

        Idempotent; later ``log_block`` calls are ignored.
        """
        if self._closed:
            return
        if self.mode != "off" and self._rec is not None:
            with contextlib.suppress(Exception):
                self.flush(timeout=5.0)
        self._stop_worker()
        if self._rec is not None:
            self._guard(self._rec.disconnect)
        if self._web_proc is not None:
            stop_process(self._web_proc)
            self._web_proc = None
        if self._web_log is not None:
            self._web_log.close()
            self._web_log = None

    def __enter__(self) -> "LiveStream":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self) -> None:
        with contextlib.suppress(Exception):
            self.close()

    # -- transport (the queue's worker calls _send) ----------------------------------

    def _schema(self, lane: str, joints: tuple[str, ...]):
        import pyarrow as pa

        key = (lane, joints)
        schema = self._schemas.get(key)
        if schema is None:
            fields = [pa.field("time", pa.duration("ns"))]
            for signal in SIGNALS:
                for joint in joints:
                    fields.append(_scalar_field(entity_path(lane, joint, signal)))
            schema = self._schemas[key] = pa.schema(fields)
        return schema

    def _send(self, lane: str, joints: tuple[str, ...], t: np.ndarray, data: np.ndarray) -> None:
        import pyarrow as pa

        cols = np.ascontiguousarray(data.reshape(len(t), -1).T)  # (signals*dof, n), signal-major
        arrays = [pa.array(np.round(t * 1e9).astype(np.int64), pa.duration("ns"))]
        arrays += [pa.array(c) for c in cols]
        batch = pa.RecordBatch.from_arrays(arrays, schema=self._schema(lane, joints))
        self._rec.send_record_batch(batch, index="time")



def _scalar_field(path: str):
    """Arrow field of ``Scalars:scalars`` at entity ``path`` (the descriptor send_columns uses)."""
    import pyarrow as pa

    return pa.field(
        f"{path}:Scalars:scalars",
        pa.float64(),
        metadata={
            "rerun:entity_path": path,
            "rerun:archetype": "rerun.archetypes.Scalars",
            "rerun:component": "Scalars:scalars",
            "rerun:component_type": "rerun.components.Scalar",
            "rerun:kind": "data",
        },
    )
