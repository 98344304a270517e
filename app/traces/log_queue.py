"""The live stream's logging queue (:class:`BlockQueue`): blocks in, one worker sending them.

The simulation thread queues a copy of each lane's newest samples (:meth:`BlockQueue._enqueue`,
microseconds) and returns; a worker thread wakes at most every ``send_interval_s``, merges what
is queued per lane and hands it to :meth:`BlockQueue._send` (the transport: rerun's, in
:class:`app.traces.live.LiveStream`). Beyond ``max_backlog_s`` per lane the oldest blocks are
dropped; anything the transport raises is counted (:attr:`BlockQueue.stats`), never raised.
"""

from __future__ import annotations

import dataclasses
import logging
import threading
import time
from typing import NamedTuple

import numpy as np

log = logging.getLogger("app.traces.live")  # the live stream's logger, as before the split


class LiveStats(NamedTuple):
    """Counters of a :class:`LiveStream` (the worker's ``busy_s`` is the time spent in rerun)."""

    blocks_in: int
    blocks_sent: int
    samples_sent: int
    dropped_blocks: int
    errors: int
    last_error: str | None
    busy_s: float


@dataclasses.dataclass
class Block:
    lane: str
    joints: tuple[str, ...]
    t: np.ndarray
    data: np.ndarray  # (n, n_signals, dof) float64


class BlockQueue:
    """Queued blocks of samples and the worker that sends them; subclasses define ``_send``.

    Args:
        threaded: send on a worker thread (started by :meth:`_start_worker`); else every
            :meth:`_enqueue` sends at once, on the caller's thread.
        send_interval_s: the worker sends at most this often (a flush sends at once).
        max_backlog_s: per lane, queued samples beyond this span [s] are dropped, oldest first.
    """

    def __init__(self, *, threaded: bool, send_interval_s: float, max_backlog_s: float) -> None:
        self._max_backlog_s = max_backlog_s
        self._send_interval_s = send_interval_s
        self._last_send = 0.0
        self._flush_requests = 0
        self._threaded = threaded
        self._closed = False
        self._lock = threading.Lock()
        self._wake = threading.Condition(self._lock)
        self._queue: list[Block] = []
        self._inflight = 0
        self._counts = dict(blocks_in=0, blocks_sent=0, samples_sent=0, dropped_blocks=0, errors=0)
        self._last_error: str | None = None
        self._busy_s = 0.0
        self._worker: threading.Thread | None = None

    def _send(self, lane: str, joints: tuple[str, ...], t: np.ndarray, data: np.ndarray) -> None:
        raise NotImplementedError

    @property
    def stats(self) -> LiveStats:
        """Counters so far (thread-safe snapshot)."""
        with self._lock:
            return LiveStats(**self._counts, last_error=self._last_error, busy_s=self._busy_s)

    def _start_worker(self, name: str) -> None:
        if self._threaded:
            self._worker = threading.Thread(target=self._run, name=name, daemon=True)
            self._worker.start()

    def _enqueue(self, block: Block) -> None:
        with self._lock:
            self._counts["blocks_in"] += 1
            self._queue.append(block)
            self._trim_backlog()
            self._wake.notify()
        if not self._threaded:
            self._drain()

    def _wait_sent(self, timeout: float) -> float | None:
        """Wait until every queued block has been sent; the deadline if it was in time, else
        None."""
        if not self._threaded:
            self._drain()
        deadline = time.monotonic() + timeout
        with self._lock:
            self._flush_requests += 1
            self._wake.notify_all()
            try:
                while self._queue or self._inflight:
                    left = deadline - time.monotonic()
                    if left <= 0:
                        return None
                    self._wake.wait(min(left, 0.05))
            finally:
                self._flush_requests -= 1
        return deadline

    def _stop_worker(self) -> None:
        """Refuse new blocks, let the worker send what is queued, and join it (5 s at most)."""
        with self._lock:
            self._closed = True
            self._wake.notify_all()
        worker = getattr(self, "_worker", None)
        if worker is not None:
            worker.join(timeout=5.0)

    def _trim_backlog(self) -> None:
        """Drop the oldest queued blocks beyond ``max_backlog_s`` per lane (lock held)."""
        span: dict[str, float] = {}
        keep = []
        for b in reversed(self._queue):
            dur = span.get(b.lane, 0.0) + (b.t[-1] - b.t[0] if len(b.t) > 1 else 0.0)
            if dur > self._max_backlog_s:
                self._counts["dropped_blocks"] += 1
                continue
            span[b.lane] = dur
            keep.append(b)
        if len(keep) != len(self._queue):
            self._queue = keep[::-1]

    def _run(self) -> None:
        """Worker: send what is queued, at most every ``send_interval_s`` (merging blocks per lane).

        rerun's cost is per chunk (one per entity and send, ~40 µs here), nearly independent of the
        number of samples, so merging blocks is what keeps logging cheap at 5x real time.
        """
        while True:
            with self._lock:
                while not self._queue and not self._closed:
                    self._wake.wait()
                if self._closed and not self._queue:
                    return
                due = self._last_send + self._send_interval_s
                while not self._closed and not self._flush_requests and time.monotonic() < due:
                    self._wake.wait(due - time.monotonic())
            self._last_send = time.monotonic()
            self._drain()

    def _drain(self) -> None:
        with self._lock:
            blocks, self._queue = self._queue, []
            self._inflight += 1
        try:
            by_lane: dict[tuple[str, tuple[str, ...]], list[Block]] = {}
            for b in blocks:
                by_lane.setdefault((b.lane, b.joints), []).append(b)
            for (lane, joints), parts in by_lane.items():
                t = np.concatenate([b.t for b in parts])
                data = np.concatenate([b.data for b in parts])
                t0 = time.perf_counter()
                ok = self._guard(lambda: self._send(lane, joints, t, data))
                with self._lock:
                    self._busy_s += time.perf_counter() - t0
                    if ok:
                        self._counts["blocks_sent"] += len(parts)
                        self._counts["samples_sent"] += len(t)
        finally:
            with self._lock:
                self._inflight -= 1
                self._wake.notify_all()

    def _guard(self, fn) -> bool:
        """Run ``fn``; count and log (once per message) anything it raises. True if it succeeded."""
        try:
            fn()
            return True
        except Exception as exc:  # the server's loop must survive any rerun failure
            self._count_error(f"{type(exc).__name__}: {exc}")
            return False

    def _count_error(self, msg: str) -> None:
        with self._lock:
            self._counts["errors"] += 1
            first = msg != self._last_error
            self._last_error = msg
        if first:
            log.warning("rerun live stream: %s", msg)
