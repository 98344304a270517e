"""The per-lane sample history that the web app's plots read: a chunked ring buffer."""

from __future__ import annotations

import threading

import numpy as np


def _blocks(samples) -> np.ndarray | None:
    """The samples' output blocks stacked, ``(n, 8, dof)`` (rows p, p_d, τ, f, f_d, σ, τ*,
    saturated as 1 / 0), if every one carries its block; else None."""
    try:
        return np.stack([s.block for s in samples])
    except AttributeError:
        return None


class History:
    """Ring buffer of the last ``capacity`` samples of one lane (each signal ``(n, dof)``).

    Samples are queued as they come and copied into the arrays in chunks (one
    ``np.array`` per signal per chunk instead of seven row writes per sample; samples of the
    compiled arm lanes, :class:`app.run.arm_lanes.KernelSample`, carry their signals as the
    rows of one block, and a chunk of them is one stack).

    Thread safety: the sim thread appends (and reads blocks for rerun) while the display
    thread reads the plots. Every read and every flush holds the history's own lock, and a
    flush takes the queue and reserves its rows before it copies, so two flushes can never
    write the same samples twice. (They could: a flush from the display thread running
    while the sim thread's rerun read flushed the same queue advanced the write index by
    the chunk twice, leaving a chunk of ten-second-old rows inside the plotted window: the
    plots then drew lines back to samples one ring length older.)
    """

    SIGNALS = ("p", "p_d", "tau", "f", "f_d", "sigma", "saturated")
    CHUNK = 128

    def __init__(self, capacity: int, dof: int) -> None:
        self.capacity, self.dof = int(capacity), int(dof)
        self.t = np.zeros(self.capacity)
        self.data = {
            s: np.zeros((self.capacity, dof), bool if s == "saturated" else float)
            for s in self.SIGNALS
        }
        self._written = 0  # samples copied into the arrays
        self._pending_t: list[float] = []
        self._pending: list = []
        self._lock = threading.RLock()

    @property
    def count(self) -> int:
        """Samples ever appended."""
        return self._written + len(self._pending)

    @property
    def pending(self) -> int:
        """Samples queued but not yet copied into the arrays."""
        return len(self._pending)

    def pending_bounded(self, bound: float) -> bool:
        """True if every queued ``p_d`` is finite and within ``±bound``."""
        pending = self._pending
        if not pending:
            return True
        blocks = _blocks(pending)
        a = np.abs(blocks[:, 1] if blocks is not None else np.stack([s.p_d for s in pending]))
        return bool(np.all(a < bound))

    def append(self, t: float, sample) -> None:
        """Store one :class:`app.run.loop.StepSample` taken at time ``t`` [s]."""
        self._pending_t.append(t)
        self._pending.append(sample)
        if len(self._pending) >= self.CHUNK:
            self.flush()

    def flush(self) -> None:
        """Copy the queued samples into the ring arrays (one stack per signal)."""
        with self._lock:
            pending, times = self._pending, self._pending_t
            if not pending:
                return
            # take the queue and reserve its rows first: a flush that runs meanwhile (or
            # from inside this one) finds an empty queue instead of the same samples
            self._pending, self._pending_t = [], []
            n = len(pending)
            start = self._written % self.capacity
            first = min(n, self.capacity - start)  # rows before the ring wraps
            blocks = {"t": np.asarray(times)}
            rows = _blocks(pending)
            for i, name in enumerate(self.SIGNALS):
                if rows is None:
                    blocks[name] = np.stack([getattr(s, name) for s in pending])
                elif name == "saturated":
                    blocks[name] = rows[:, 7] != 0.0
                else:
                    blocks[name] = rows[:, i]
            for name, block in blocks.items():
                dst = self.t if name == "t" else self.data[name]
                dst[start : start + first] = block[:first]
                if first < n:
                    dst[: n - first] = block[first:]
            self._written += n

    def since(self, start: int, signals=None) -> tuple[np.ndarray, dict[str, np.ndarray], int]:
        """Samples with absolute index ``>= start`` (clipped to what is kept), and the end
        index; ``signals`` limits which arrays are copied (default all)."""
        with self._lock:
            self.flush()
            end = self._written
            start = min(max(start, end - self.capacity, 0), end)
            names = self.SIGNALS if signals is None else signals
            a, b = start % self.capacity, end % self.capacity
            if start == end:
                a = b = 0
            elif b <= a:  # the rows wrap round the ring: two slices (copies)
                def take(x):
                    return np.concatenate([x[a:], x[:b]])

                return take(self.t), {s: take(self.data[s]) for s in names}, end
            return self.t[a:b].copy(), {s: self.data[s][a:b].copy() for s in names}, end

    def last(self, seconds: float, dt: float, signals=None):
        """The last ``seconds`` of samples, oldest first: ``(t, {signal: array})``."""
        with self._lock:
            self.flush()
            n = min(self._written, self.capacity, int(round(seconds / dt)))
            t, d, _ = self.since(self._written - n, signals)
            return t, d
