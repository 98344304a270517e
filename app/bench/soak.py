"""``psmc-tuner bench --soak SECONDS``: the memory of a real ``serve`` process over minutes.

Starts ``python -m app serve`` (default preset, playing in real time, no tab open, rerun
serving unless told otherwise) exactly as a user does, samples the process's resident memory
(``VmRSS``) and CPU time from ``/proc`` every ``interval`` seconds, then stops it with SIGTERM
(the same clean shutdown as Ctrl-C). The gRPC server keeps at most ``--rerun-memory`` of rerun
history (256 MiB by default), so the RSS should level off after a few minutes instead of
growing with the run (issue 11: 448 MB -> 1.78 GB in 25 min with rerun's own 1 GiB).

Linux only (``/proc``). Not part of pytest: a soak worth the name takes at least 10 minutes.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Callable, NamedTuple

import numpy as np

from app.bench.rows import Row
from app.traces import DEFAULT_SERVER_MEMORY, parse_memory_limit
from app.traces.viewer_process import free_port, stop_process

MB = 1e6

#: RSS slope [MB/min] over the last third of a soak that counts as levelled off: a 6-joint lane
#: fills rerun's history at ~55 MB/min (50 MB/min with rerun's own 1 GiB, issue 11), and stops
#: once the limit is reached, about 5 min into a soak at the default 256 MiB.
SLOPE_MAX_MB_PER_MIN = 5.0


class SoakSample(NamedTuple):
    """One reading: ``t`` [s] since the server answered, RSS [bytes] of the server and of its
    child processes (rerun's web viewer), and the server's CPU time [s] so far."""

    t: float
    rss: int
    children_rss: int
    cpu: float


class SoakResult(NamedTuple):
    samples: list[SoakSample]
    rerun: str  # what came of rerun: "rerun serving", "rerun disabled: ...", "--rerun off"
    memory: str  # --rerun-memory given ("default" when not)


def _proc_stat(pid: int) -> list[str]:
    with open(f"/proc/{pid}/stat") as f:
        return f.read().rsplit(")", 1)[1].split()


def _rss(pid: int) -> int:
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) * 1024
    return 0


def _cpu(pid: int) -> float:
    st = _proc_stat(pid)
    return (int(st[11]) + int(st[12])) / os.sysconf("SC_CLK_TCK")


def _children(pid: int) -> list[int]:
    kids = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                if int(_proc_stat(int(entry))[1]) == pid:
                    kids.append(int(entry))
            except (OSError, ValueError, IndexError):
                pass
    return kids


def _children_rss(pid: int) -> int:
    total = 0
    for kid in _children(pid):
        try:
            total += _rss(kid)
        except OSError:
            pass
    return total


def soak(
    seconds: float,
    rerun: str = "serve",
    rerun_memory: str | None = None,
    compare: bool = False,
    interval: float = 10.0,
    startup_timeout: float = 300.0,
    progress: Callable[[str], None] | None = None,
) -> SoakResult:
    """Run ``psmc-tuner serve`` for ``seconds`` after it answers and sample it (see module doc).

    Raises:
        RuntimeError: the server exited or did not come up within ``startup_timeout`` seconds
            (the message carries the end of its output).
        OSError: no ``/proc`` (not Linux).
    """
    if not os.path.isdir("/proc/self"):
        raise OSError("the soak reads /proc (Linux only)")
    root = Path(__file__).resolve().parents[2]
    args = [sys.executable, "-m", "app", "serve", "--port", str(free_port()), "--rerun", rerun]
    if rerun_memory is not None:
        args += ["--rerun-memory", rerun_memory]
    if compare:
        args.append("--compare")
    with tempfile.TemporaryFile() as log:
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        proc = subprocess.Popen(args, cwd=root, stdin=subprocess.DEVNULL, stdout=log,
                                stderr=subprocess.STDOUT, env=env)

        def output() -> str:
            log.seek(0)
            return log.read().decode(errors="replace")

        try:
            deadline = time.monotonic() + startup_timeout
            while "web app on http" not in output():
                if proc.poll() is not None or time.monotonic() > deadline:
                    tail = " | ".join(output().strip().splitlines()[-3:]) or "no output"
                    raise RuntimeError(f"serve did not come up (exit {proc.poll()}): {tail}")
                time.sleep(0.2)
            text = output()
            status = f"--rerun {rerun}"
            for line in text.splitlines():
                if "rerun viewer on" in line:
                    status = "rerun serving"
                elif "rerun disabled" in line:
                    status = line.split("psmc-tuner: ", 1)[-1]
            samples = []
            t0 = time.monotonic()
            next_note = 60.0
            while True:
                t = time.monotonic() - t0
                if proc.poll() is not None:
                    tail = " | ".join(output().strip().splitlines()[-3:])
                    raise RuntimeError(f"serve exited during the soak (exit {proc.returncode}): "
                                       f"{tail}")
                samples.append(SoakSample(t, _rss(proc.pid), _children_rss(proc.pid),
                                          _cpu(proc.pid)))
                if progress is not None and t >= next_note:
                    next_note += 60.0
                    progress(f"soak: {t:.0f}/{seconds:.0f} s, RSS {samples[-1].rss / MB:.0f} MB")
                if t >= seconds:
                    break
                time.sleep(min(interval, max(0.0, seconds - t)))
        finally:
            stop_process(proc, signal.SIGTERM, timeout=20.0)
    return SoakResult(samples, status, rerun_memory or "default")


def _slope_mb_per_min(samples: list[SoakSample]) -> float | None:
    """Least-squares RSS slope over the last third of the run [MB/min]."""
    tail = samples[len(samples) * 2 // 3:]
    if len(tail) < 3 or tail[-1].t - tail[0].t <= 0:
        return None

    t = np.array([s.t for s in tail])
    r = np.array([s.rss for s in tail], dtype=float)
    return float(np.polyfit(t, r, 1)[0]) * 60.0 / MB


def soak_rows(result: SoakResult, limit_bytes: float | None) -> list[Row]:
    """The bench rows of one soak; ``limit_bytes``: the rerun history limit (for the target)."""
    s = result.samples
    first, last = s[0], s[-1]
    rerun = result.rerun
    if "serving" in rerun:
        rerun += f", --rerun-memory {result.memory}"
    sec = f"soak: serve process for {last.t:.0f} s, no tab open, {rerun} (issue 11)"
    growth = (last.rss - first.rss) / MB
    rows = [
        Row(sec, "RSS at start (server answers)", first.rss / MB, "MB"),
        Row(sec, "RSS at end", last.rss / MB, "MB",
            note=f"peak {max(x.rss for x in s) / MB:.0f} MB"),
    ]
    note = ""
    if limit_bytes is not None:
        note = (f"rerun history limit {limit_bytes / MB:.0f} MB (its count of the Arrow payload; "
                f"the heap holds it with some slack)")
    rows.append(Row(sec, "RSS growth, start to end", growth, "MB", note=note))
    slope = _slope_mb_per_min(s)
    if slope is not None:
        target = status = ""
        if limit_bytes is not None:  # the history is full after limit / rate: flat from then on
            target = f"<= {SLOPE_MAX_MB_PER_MIN:g}"
            status = "PASS" if slope <= SLOPE_MAX_MB_PER_MIN else "MISS"
        rows.append(Row(sec, "RSS slope over the last third", slope, "MB/min", target=target,
                        status=status, note="levels off once the history is full (~5 min)"))
    rows.append(Row(sec, "child processes' RSS at end", last.children_rss / MB, "MB",
                    note="rerun's web viewer server"))
    cpu = (last.cpu - first.cpu) / (last.t - first.t) if last.t > first.t else None
    rows.append(Row(sec, "server CPU per second", cpu, "core-s/s", note=result.rerun))
    return rows


def limit_in_bytes(memory: str | None) -> float | None:
    """``--rerun-memory`` in bytes (None for a share of RAM, which has no fixed size here)."""
    text = parse_memory_limit(memory or DEFAULT_SERVER_MEMORY)
    units = {"B": 1, "kB": 1e3, "MB": 1e6, "GB": 1e9, "TB": 1e12,
             "KiB": 2**10, "MiB": 2**20, "GiB": 2**30, "TiB": 2**40}
    for unit in sorted(units, key=len, reverse=True):
        if text.endswith(unit):
            return float(text[: -len(unit)]) * units[unit]
    return None
