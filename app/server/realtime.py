"""The simulation's real-time side: pacing, play / pause / speed, stepping, divergence.

:class:`RealTime` is a mixin of :class:`app.server.sim.Simulation`, split out of it so the
lanes and their parameters (``sim.py``) read apart from the thread that runs them. It
owns no state of its own: it uses the simulation's lock (``_lock``), wake event
(``_wake``), stop event (``_stop``), thread handle, lanes, ``dt``, ``k`` / ``t``,
``scenario``, ``config``, ``events``, the rerun stream ``live`` and the real-time figures
(``realtime_factor``, ``capacity``, ``missed_steps`` and their one-second window).

Threading: one lock guards the lanes. The background thread (:meth:`RealTime.start`)
steps a block of ``block_steps`` samples per lock acquisition, so a GUI callback waits at
most a few milliseconds; parameter changes apply from the next control step. Between
blocks it sleeps until the next block is due (one timed wait on an event that play, pause,
speed, reset and stop set), it does not poll.
"""

from __future__ import annotations

import dataclasses
import math
import threading
import time
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from app.server.sim import SimLane

#: A lane whose joint positions exceed this bound [rad or m] has run away.
RUNAWAY_POSITION = 1e3


class SimInputError(ValueError):
    """A value typed into the panel is out of range; the message names field and range."""


@dataclasses.dataclass
class SimEvent:
    """A user-facing message from the simulation (shown as a notification)."""

    kind: str  # "diverged" | "finished" | "info" | "error"
    message: str
    lane: str | None = None


class RealTime:
    """Running the lanes: real-time pacing, play / pause / speed, headless stepping."""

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

    def single_step(self, n: int = 1) -> None:
        """Advance exactly ``n`` samples (paused stepping)."""
        with self._lock:
            self._step_n(int(n))

    def advance(self, seconds: float) -> None:
        """Step ``seconds`` of simulated time now (headless: tests, bench)."""
        n = int(round(seconds / self.dt))
        while n > 0:
            m = min(n, 100)
            with self._lock:
                done = self._step_n(m)
            n -= m
            self._log_rerun()
            if done < m:  # the scenario finished: stop there, as playing does
                return

    def _step_n(self, n: int) -> int:
        """Step every live lane ``n`` samples (lock held); returns the samples stepped
        (fewer when the scenario reaches its end, :meth:`_finish`)."""
        dt = self.dt
        scripted = self.scenario.hand_motion != "none"
        end = None if self.finished else self.scenario_end
        for i in range(n):
            if end is not None and self.t >= end - 0.5 * dt:
                self._finish(end)
                return i
            t = self.t
            if scripted:
                d = self._script_displacement(t)
                for sl in self.lanes:
                    sl.plant.hand_target = sl.home_tool + d
            for sl in self.lanes:
                if sl.diverged:
                    continue
                try:
                    sample = sl.lane.step(t)
                except (ArithmeticError, ValueError, np.linalg.LinAlgError, RuntimeError) as exc:
                    self._diverge(sl, f"{type(exc).__name__}: {exc}")
                    continue
                h = sl.history
                h.append(t, sample)
                if sl.lane.diverged:
                    self._diverge(sl, "the arm's state is not finite or ran away")
                elif h.pending >= h.CHUNK - 1 and not h.pending_bounded(RUNAWAY_POSITION):
                    # the virtual object (p_d) ran away: checked once per history chunk
                    self._diverge(sl, f"the virtual object ran away (|p_d| > {RUNAWAY_POSITION:g})")
            self.k += 1
            self.t = self.k * dt
        return n

    def _finish(self, end: float) -> None:
        """The scenario ran its duration: pause once and say so (play goes on past it)."""
        self.finished = True
        self.playing = False
        self.events.put(
            SimEvent(
                "finished",
                f"scenario {self.scenario.kind} finished at t = {end:g} s (its duration); "
                "press play to go on past it, or reset",
            )
        )

    def _diverge(self, sl: SimLane, reason: str) -> None:
        sl.diverged, sl.reason = True, reason
        self.events.put(
            SimEvent(
                "diverged",
                f"lane {sl.name} diverged at t = {self.t:.3f} s "
                f"({reason}); it is paused, press reset",
                sl.name,
            )
        )

    def _log_rerun(self, force: bool = False) -> None:
        """Send the samples logged since the last block to rerun (``rr.send_columns``)."""
        if self.live is None:
            return
        for sl in self.lanes:
            h = sl.history
            if not force and (h.count - sl.logged) * self.dt < self.config.rerun_block_seconds:
                continue
            if h.count == sl.logged:
                continue
            t, signals, end = h.since(sl.logged)
            sl.logged = end
            try:
                self.live.log_block(sl.name, t, signals)
            except Exception as exc:  # noqa: BLE001 - rerun trouble must not stop the sim
                self.live_error = f"rerun logging stopped: {exc}"
                self.events.put(SimEvent("error", self.live_error))
                self.live = None
                return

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
                self.events.put(SimEvent("error", f"simulation error: {type(exc).__name__}: {exc}"))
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
        if self._anchor is None:
            self._anchor = (now, self.k)
        wall0, k0 = self._anchor
        block = self.config.block_steps
        speed, dt = self._speed, self.dt
        done = self.k - k0
        due = int((now - wall0) * speed / dt) - done
        max_lag = int(0.25 / dt)
        if due > max_lag:  # fell behind: drop the backlog instead of sprinting after it
            self.missed_steps += due - block
            self._anchor = (now, self.k)
            due = block
        if due < block:  # sleep until a whole block is due
            self._wait(wall0 + (done + block) * dt / speed - now)
            return
        c0 = time.perf_counter()
        with self._lock:
            n = block if self._anchor is not None else 0  # a reset while we slept
            self._step_n(n)
        self._log_rerun()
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
