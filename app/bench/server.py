"""Bench of the web app's serve loop (``psmc-tuner bench``): headless, no browser.

Three arm lanes (PSMC2+AFF, PSMC+AFF, SPID+AFF) with a hand being dragged round a circle,
the viser scene redrawn at 30 Hz of simulated time, readouts and uPlot plots at 4 Hz,
and the 1 kHz signals logged to rerun in blocks (``save`` mode, to a temporary file, so
no viewer is needed). Reported: the real-time factor of that loop stepped as fast as it
goes (target ≥ 5×, so 1 kHz is never missed while someone drags), its parts, and a
paced real-time run with the display thread on, counting missed samples.

:func:`serve_cpu_section`: the CPU a real ``serve`` process uses per second while it
simulates in real time with no tab open (1 lane and 3 lanes, ``--rerun serve`` and ``off``),
measured from that process's own CPU time (targets 0.10 and 0.30 core-s/s with rerun).
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import NamedTuple

import numpy as np

from app.bench.runner import BenchContext, Row, register
from app.server.panel_ranges import PLOT_SIGNALS
from app.sim import Simulation
from app.traces import LiveStream
from app.traces.viewer_process import free_port
from controllers import LABELS

TARGET_REALTIME = 5.0


class BenchRow(NamedTuple):
    """One figure: name, value, unit, and the target it is held against (None: informative)."""

    name: str
    value: float
    unit: str
    target: str | None = None
    ok: bool | None = None


#: Targets of issue 11 (2-core machine): a scene frame of 3 arms with ghosts, and the
#: readouts plus plots of one update.
SCENE_FRAME_MAX_MS = 1.0
READOUT_MAX_MS = 2.0


def _circle(t: float, radius: float = 0.08, period: float = 2.0) -> np.ndarray:
    w = 2 * math.pi / period
    return np.array([0.0, radius * math.sin(w * t), radius * (1 - math.cos(w * t))])


def bench_rows(seconds: float = 3.0, realtime_seconds: float = 2.0) -> list[BenchRow]:
    """Measure the serve loop; ``seconds`` of simulated time stepped flat out, then
    ``realtime_seconds`` paced to real time with the display thread running."""
    import viser

    from app.server.app import READOUT_HZ, SCENE_HZ, TunerApp

    tmp = Path(tempfile.mkdtemp(prefix="psmc-bench-"))
    live = LiveStream(f"save:{tmp / 'bench.rrd'}", lanes=[LABELS["psmc2+aff"]], dof=1)
    sim = Simulation(live=live)
    sim.set_compare(True)
    with contextlib.redirect_stdout(io.StringIO()):
        server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    app = TunerApp(server, sim, start_thread=False)
    rows: list[BenchRow] = []
    try:
        dt = sim.dt
        block = int(round(1.0 / SCENE_HZ / dt))
        readout_every = max(1, int(round(SCENE_HZ / READOUT_HZ)))
        sim.hand_displacement = _circle(0.0)
        sim.advance(0.2)  # warm-up (first FK, first messages)
        n_blocks = int(round(seconds / (block * dt)))
        t_step = t_scene = t_read = 0.0
        w0, c0 = time.perf_counter(), time.process_time()
        clock = time.thread_time  # the parts: CPU of this thread (wall counts other load)
        for i in range(n_blocks):
            a = clock()
            sim.hand_displacement = _circle(sim.t)
            sim.advance(block * dt)  # includes the rerun log blocks
            b = clock()
            snap = app.refresh()
            c = clock()
            if i % readout_every == 0:
                app.update_readouts(snap)
                app.update_plots(sim.history(5.0, PLOT_SIGNALS))
            d = clock()
            t_step += b - a
            t_scene += c - b
            t_read += d - c
        wall = time.perf_counter() - w0
        cpu = time.process_time() - c0
        sim_time = n_blocks * block * dt
        rtf = sim_time / wall
        steps = n_blocks * block
        cpu_rtf = sim_time / cpu
        rows.append(
            BenchRow(
                "serve loop, 3 arm lanes + scene 30 Hz + plots + rerun: sim time "
                "per CPU second of the process",
                cpu_rtf,
                "x",
                f">= {TARGET_REALTIME:g}x",
                cpu_rtf >= TARGET_REALTIME,
            )
        )
        rows.append(
            BenchRow("  same, per wall second (inflated by other load on the machine)", rtf, "x")
        )
        rows.append(
            BenchRow("  machine load average (1 min) during the bench", os.getloadavg()[0], "")
        )
        rows.append(
            BenchRow(
                "  3 lanes stepped together (incl. history + rerun blocks), CPU per sample",
                t_step / steps * 1e6,
                "us",
            )
        )
        scene_ms = t_scene / n_blocks * 1e3
        rows.append(
            BenchRow(
                "  scene update (3 arms + ghosts + hand marks, 30 Hz), CPU per frame",
                scene_ms,
                "ms",
                f"<= {SCENE_FRAME_MAX_MS:g} ms",
                scene_ms <= SCENE_FRAME_MAX_MS,
            )
        )
        read_ms = t_read / max(1, math.ceil(n_blocks / readout_every)) * 1e3
        rows.append(
            BenchRow(
                "  readouts + 3 uPlot plots (4 Hz), CPU per update",
                read_ms,
                "ms",
                f"<= {READOUT_MAX_MS:g} ms",
                read_ms <= READOUT_MAX_MS,
            )
        )
        diverged = [sl.name for sl in sim.lanes if sl.diverged]
        rows.append(
            BenchRow(
                "  lanes diverged during the bench", float(len(diverged)), "", "0", not diverged
            )
        )

        # paced: the real-time thread + display thread, someone dragging at 30 Hz
        app2 = TunerApp(server, sim, start_thread=True)
        sim.reset()
        missed0 = sim.missed_steps
        sim.start()
        sim.play()
        t0 = time.perf_counter()
        k0 = sim.k
        while time.perf_counter() - t0 < realtime_seconds:
            app2.move_hand(app2.home_world() + _circle(time.perf_counter() - t0))
            time.sleep(1.0 / 30.0)
        elapsed = time.perf_counter() - t0
        sim.pause()
        advanced = (sim.k - k0) * dt
        missed = sim.missed_steps - missed0
        rows.append(
            BenchRow(
                "paced run (sim thread + 30 Hz display + drag): sim time / wall time",
                advanced / elapsed,
                "x",
                "~1.0x",
                abs(advanced / elapsed - 1.0) < 0.05,
            )
        )
        rows.append(
            BenchRow(
                "  samples missed (dropped to catch up with real time)",
                float(missed),
                "",
                "0",
                missed == 0,
            )
        )
        rows.append(
            BenchRow("  headroom while paced (sim time per compute second)", sim.capacity, "x")
        )
        sim.stop()
        app2.close()
    finally:
        app.close()
        sim.stop()
        server.stop()
        live.close()
    return rows


@register
def serve_section(ctx: BenchContext) -> list[Row]:
    """:func:`bench_rows` as bench rows (3 arm lanes, scene, plots, rerun)."""
    sec = "serve loop (app.bench.server)"
    seconds, realtime = (1.0, 0.5) if ctx.quick else (3.0, 2.0)
    out = io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(out):
        their_rows = bench_rows(seconds=seconds, realtime_seconds=realtime)
    rows = []
    for r in their_rows:
        status = "" if r.ok is None else ("PASS" if r.ok else "MISS")
        rows.append(Row(sec, r.name, float(r.value), r.unit, None, r.target or "", status))
    return rows


# ---------------------------------------------------------------------------------------
# CPU of a real serve process, simulating in real time with no tab open (issue 11)
# ---------------------------------------------------------------------------------------

#: core-seconds per second of real-time simulation, no tab open, rerun serving (issue 11).
IDLE_CPU_MAX = {1: 0.10, 3: 0.30}

#: Runs in a fresh interpreter: ``serve()`` exactly as ``psmc-tuner serve`` starts it, then
#: the process's own CPU time (every thread: sim, display, viser, rerun) over a window.
_SERVE_PROBE = """
import contextlib, io, json, os, sys, time
warm, secs, rerun, compare, port = float(sys.argv[1]), float(sys.argv[2]), sys.argv[3], \
    sys.argv[4] == "1", int(sys.argv[5])
from app.server.app import serve
with contextlib.redirect_stdout(io.StringIO()):
    app = serve(port=port, rerun=rerun, compare=compare, block=False)
sim = app.sim
time.sleep(warm)
kids = []
for line in os.popen(f"ps -o pid= --ppid {os.getpid()}"):
    kids.append(int(line))
def child_cpu():
    total = 0.0
    for pid in kids:
        try:
            with open(f"/proc/{pid}/stat") as f:
                st = f.read().rsplit(")", 1)[1].split()
            total += (int(st[11]) + int(st[12])) / os.sysconf("SC_CLK_TCK")
        except (OSError, ValueError, IndexError):
            pass
    return total
k0, m0, ch0 = sim.k, sim.missed_steps, child_cpu()
w0, c0 = time.perf_counter(), time.process_time()
time.sleep(secs)
c1, w1 = time.process_time(), time.perf_counter()
k1, m1, ch1 = sim.k, sim.missed_steps, child_cpu()
print(json.dumps({"cpu": c1 - c0, "wall": w1 - w0, "sim": (k1 - k0) * sim.dt,
                  "missed": m1 - m0, "children": ch1 - ch0, "lanes": len(sim.lanes),
                  "rerun": sim.live is not None,
                  "clients": len(app.server.get_clients())}), flush=True)
app.close()
sim.stop()
app.server.stop()
if sim.live is not None:
    sim.live.close()
"""


def serve_cpu(rerun: str, compare: bool, seconds: float, warm: float = 3.0) -> dict:
    """Start ``serve`` in a fresh process (default preset, playing, no tab), wait ``warm``
    seconds, then measure its CPU time over ``seconds`` of wall time.

    Returns ``cpu`` (core-seconds, all threads), ``wall``, ``sim`` (simulated seconds),
    ``missed`` (samples dropped), ``children`` (CPU of child processes: rerun's web
    viewer), ``lanes``, ``rerun`` (the stream came up) and ``clients`` (0: no tab open).
    """
    root = Path(__file__).resolve().parents[2]
    args = [sys.executable, "-c", _SERVE_PROBE, str(warm), str(seconds), rerun,
            "1" if compare else "0", str(free_port())]
    res = subprocess.run(args, cwd=root, capture_output=True, text=True,
                         timeout=120 + warm + seconds)
    lines = [ln for ln in res.stdout.splitlines() if ln.startswith("{")]
    if res.returncode != 0 or not lines:
        tail = (res.stderr.strip().splitlines() or ["no output"])[-1]
        raise RuntimeError(f"serve probe failed (exit {res.returncode}): {tail}")
    return json.loads(lines[-1])


@register
def serve_cpu_section(ctx: BenchContext) -> list[Row]:
    """The serve process's CPU per second of real-time simulation, no tab open: 1 lane and
    3 lanes (compare), rerun serving and off."""
    sec = "serve process, playing in real time, no tab open (issue 11)"
    seconds = 4.0 if ctx.quick else 10.0
    rows = []
    for lanes in (1, 3):
        for rerun in ("serve", "off"):
            name = f"{lanes} lane{'s' if lanes > 1 else ''}, --rerun {rerun}: CPU per second"
            try:
                r = serve_cpu(rerun, lanes == 3, seconds)
            except (OSError, RuntimeError, ValueError) as exc:
                rows.append(Row(sec, name, None, "", status="n/a", note=str(exc)))
                continue
            per = r["cpu"] / r["wall"]
            ctx.figures[f"serve.cpu_{lanes}_{rerun}"] = per
            note = (f"sim/wall {r['sim'] / r['wall']:.3f}, {r['missed']} samples missed, "
                    f"{r['lanes']} lanes, {r['clients']} tabs")
            if rerun == "serve":
                note += f"; rerun web viewer process {r['children'] / r['wall']:.3f} core-s/s"
                if not r["rerun"]:
                    note += "; rerun did NOT start"
            target, status = "", ""
            if rerun == "serve":
                limit = IDLE_CPU_MAX[lanes]
                target = f"<= {limit:g}"
                status = "PASS" if per <= limit and r["rerun"] else "MISS"
            rows.append(Row(sec, name, per, "core-s/s", None, target, status, note))
    return rows


def main() -> int:
    """Print the rows (``python -m app.bench.server``)."""
    for r in bench_rows():
        mark = "" if r.ok is None else ("  OK" if r.ok else "  MISSED")
        target = f"  (target {r.target})" if r.target else ""
        print(f"{r.name:78s} {r.value:10.2f} {r.unit}{target}{mark}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
