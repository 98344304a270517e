"""The simulation's clock: pacing to real time × speed on its own thread, play / pause.

:class:`Clock` is a part of :class:`app.sim.Simulation` (composition, not a mixin). It
owns its thread, its wake and stop events, ``playing``, ``speed``, and the real-time figures
(``realtime_factor``, ``capacity``, ``missed_steps`` and their one-second window). What it
steps it is given, as callables: ``step(n)`` (called with the lock held), ``after_block()``
(outside the lock: the rerun block), ``samples()`` (samples stepped so far) and ``dt()``.

Threading: one lock (the simulation's) guards the lanes. The background thread
(:meth:`Clock.start`) steps a block of ``block_steps`` samples per lock acquisition, so a GUI
callback waits at most a few milliseconds; parameter changes apply from the next control step.
Between blocks it sleeps until the next block is due (one timed wait on an event that play,
pause, speed, reset and stop set), it does not poll.
"""

from __future__ import annotations

import collections
import dataclasses
import math
import queue
import threading
import time
from typing import Callable

from controllers.errors import PsmcError

#: A lane whose joint positions exceed this bound [rad or m] has run away.
RUNAWAY_POSITION = 1e3


class SimInputError(PsmcError, ValueError):
    """A value typed into the panel is out of range; the message names field and range."""


@dataclasses.dataclass
class SimEvent:
    """A user-facing message from the simulation (shown as a notification)."""

    kind: str  # "diverged" | "finished" | "info" | "error"
    message: str
    lane: str | None = None


class Clock:
    """Paces ``step`` to real time × :attr:`speed` on a background thread.

    Args:
        lock: the lock that guards what ``step`` changes (held around each ``step``).
        step: ``step(n)`` advances ``n`` samples.
        after_block: called after each block, outside the lock.
        samples: how many samples have been stepped so far (by anyone).
        dt: the sample time [s] (read at each block: a preset may change it).
        events: where a failure of the thread is reported (a :class:`SimEvent`).
        speed: sim seconds per wall second at first.
        block_steps: samples stepped per lock acquisition.
    """

    def __init__(
        self,
        lock: threading.RLock,
        step: Callable[[int], int],
        after_block: Callable[[], None],
        samples: Callable[[], int],
        dt: Callable[[], float],
        events: queue.Queue,
        speed: float = 1.0,
        block_steps: int = 10,
    ) -> None:
        self._lock = lock
        self._step = step
        self._after_block = after_block
        self._samples = samples
        self._dt = dt
        self._events = events
        self.block_steps = int(block_steps)
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._wake = threading.Event()  # set to cut the thread's wait short
        self.playing = False
        self._speed = float(speed)
        self._anchor: tuple[float, int] | None = None  # (wall time, samples) pacing starts at
        self.realtime_factor = 0.0  # sim seconds per wall second while playing
        self.capacity = 0.0  # sim seconds per second of compute (how far above real time)
        self.missed_steps = 0  # samples dropped because the thread fell behind real time
        # (wall, sim seconds, busy seconds) of the blocks of the last second, and their sums
        self._rtf_window: collections.deque[tuple[float, float, float]] = collections.deque()
        self._rtf_sums = [0.0, 0.0]

    @property
    def speed(self) -> float:
        """Sim seconds per wall second (1 = real time, 0.1 = slow motion)."""
        return self._speed

    @speed.setter
    def speed(self, value: float) -> None:
        try:
            value = float(value)
        except (TypeError, ValueError):
            raise SimInputError(f"speed must be a number, got {value!r}") from None
        if not (math.isfinite(value) and 0.01 <= value <= 10.0):
            raise SimInputError(f"speed = {value!r} is out of range; allowed range [0.01, 10]")
        with self._lock:
            self._speed = value
            self._anchor = None
        self._wake.set()

    def play(self) -> None:
        """Run in real time × :attr:`speed` (with :meth:`start`)."""
        with self._lock:
            self.playing = True
            self._anchor = None
        self._wake.set()

    def pause(self) -> None:
        """Stop advancing time (state kept)."""
        with self._lock:
            self.playing = False
        self._wake.set()

    def restart(self) -> None:
        """A new run starts (a reset, lock held): pace from now, count its missed samples only."""
        self._anchor = None
        # Samples the old run could not keep up with (e.g. while new lanes were being built)
        # belong to that run; the count shown is for the current one.
        self.missed_steps = 0

    def start(self) -> None:
        """Start the background thread that paces the lanes to real time × speed."""
        if self._thread is not None and self._thread.is_alive():
            return
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="psmc-sim", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Stop the background thread (state kept)."""
        self._stop.set()
        self._wake.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self._thread = None

    def _run(self) -> None:
        self._anchor = None
        while not self._stop.is_set():
            try:
                self._tick()
            except Exception as exc:  # noqa: BLE001 - the thread must survive anything
                self._events.put(SimEvent("error",
                                          f"simulation error: {type(exc).__name__}: {exc}"))
                self.playing = False
                time.sleep(0.05)

    def _wait(self, seconds: float) -> None:
        """Sleep ``seconds`` or until :attr:`_wake` is set (play, pause, speed, stop)."""
        if seconds > 0.0 and self._wake.wait(seconds):
            self._wake.clear()

    def _tick(self) -> None:
        """Step one block if one is due, else sleep until it is (no polling)."""
        if not self.playing:
            self._anchor = None
            self.realtime_factor = 0.0
            self._rtf_window.clear()
            self._rtf_sums = [0.0, 0.0]
            self._wait(0.25)
            return
        now = time.perf_counter()
        k = self._samples()
        if self._anchor is None:
            self._anchor = (now, k)
        wall0, k0 = self._anchor
        block = self.block_steps
        speed, dt = self._speed, self._dt()
        done = k - k0
        due = int((now - wall0) * speed / dt) - done
        max_lag = int(0.25 / dt)
        if due > max_lag:  # fell behind: drop the backlog instead of sprinting after it
            self.missed_steps += due - block
            self._anchor = (now, k)
            due = block
        if due < block:  # sleep until a whole block is due
            self._wait(wall0 + (done + block) * dt / speed - now)
            return
        c0 = time.perf_counter()
        with self._lock:
            n = block if self._anchor is not None else 0  # a reset while we slept
            self._step(n)
        self._after_block()
        c1 = time.perf_counter()
        self._measure(c1, n * dt, c1 - c0)

    def _measure(self, wall: float, sim_dt: float, busy: float) -> None:
        """Real-time factor and capacity over the last second (running sums, O(1))."""
        w, sums = self._rtf_window, self._rtf_sums
        w.append((wall, sim_dt, busy))
        sums[0] += sim_dt
        sums[1] += busy
        while wall - w[0][0] > 1.0:
            _, old_sim, old_busy = w.popleft()
            sums[0] -= old_sim
            sums[1] -= old_busy
        span = wall - w[0][0]
        if span > 0.2:  # the first block of the window opens it: its work is not counted
            sim = sums[0] - w[0][1]
            cpu = sums[1] - w[0][2]
            self.realtime_factor = sim / span
            self.capacity = sim / cpu if cpu > 0 else 0.0
