"""Bench section: robust tuning (:mod:`app.robust`): ``robust`` on a 1-DOF preset and on
exp4, a 128 × 128 map, ``tune`` on Exp. I rubber. Wall time of one run each (the machine's
load average is in the note: on the shared 2-core machine it moves the figures by a factor
of 2 or more).
``--quick`` runs smaller versions (fewer samples, shorter runs, fewer trials), noted."""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path

from app.bench.runner import BenchContext, Row, register

SECTION = "robust tuning (app.robust)"


def _load() -> str:
    return f"load {os.getloadavg()[0]:.1f}" if hasattr(os, "getloadavg") else "load ?"


def _cpu() -> float:
    """CPU seconds of this process and of its finished children (a closed worker pool)."""
    try:
        import resource
    except ImportError:  # not on this system (Windows): no figure
        return float("nan")
    own, kids = (resource.getrusage(w) for w in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN))
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def _status(value: float, target: float, full: bool) -> str:
    if not full:
        return "n/a"
    return "PASS" if value <= target else "MISS"


@register
def robust_section(ctx: BenchContext) -> list[Row]:
    from app.io.presets import load_preset
    from app.robust import uncertainty as unc
    from app.robust.compute import compute_robust
    from app.robust.tune import TuneSetup, run_tune

    full = not ctx.quick
    rows = []
    box_1dof = ["mass:6:10", "coulomb:5:15", "viscous:2.5:20", "rubber_factor:0.5:2"]
    p = load_preset("exp1-rubber")
    box = unc.make_box(p, box_1dof)
    n = 64 if full else 17
    s = unc.make_samples(p, box, n)
    compute_robust(p, box, unc.make_samples(p, box, 17), ["psmc2+aff"], 0.2, "serial")  # warm
    t0 = time.perf_counter()
    r = compute_robust(p, box, s, ["psmc2+aff"], None, "auto")
    wall = time.perf_counter() - t0
    rows.append(Row(SECTION, f"robust exp1-rubber, {n} samples × 4 s, one scheme", wall, "s",
                    target="<= 2 s (64 samples)", status=_status(wall, 2.0, full),
                    note=f"{n * 4000 / wall:.3g} lane-steps/s on {r.executor}; {_load()}"))

    arm = load_preset("exp4")
    abox = unc.make_box(arm, ["coulomb:0.5:1.5", "viscous:0.5:4", "hand_period:0.9:1.1"])
    n_arm, dur = (64, 12.0) if full else (9, 3.0)
    t0 = time.perf_counter()
    r = compute_robust(arm, abox, unc.make_samples(arm, abox, n_arm), ["psmc2+aff"], dur,
                       "local")
    wall = time.perf_counter() - t0
    steps = n_arm * dur / arm.dt
    rows.append(Row(SECTION, f"robust exp4, {n_arm} samples × {dur:g} s, one scheme", wall, "s",
                    target="<= 30 s (64 × 12 s)", status=_status(wall, 30.0, full),
                    note=f"{steps / wall:.3g} lane-steps/s (6-DOF, one run per task, "
                    f"not batched: pinocchio's crba + nle per sample) on {r.executor}; "
                    f"{_load()}"))

    from app.map.axes import parse_axis
    from app.map.compute import compute_map

    cells = 128 if full else 32
    x, y = parse_axis(f"K:1e4:3e5:{cells}", p), parse_axis(f"L:1e4:3e5:{cells}", p)
    cpu0 = _cpu()
    t0 = time.perf_counter()
    m = compute_map(p, x, y, ["psmc2+aff"], 2.0, "local")
    wall = time.perf_counter() - t0
    cpu = _cpu() - cpu0
    rows.append(Row(SECTION, f"map exp1-rubber K × L, {cells} × {cells} cells × 2 s", wall, "s",
                    target="<= 5 s (128 × 128)", status=_status(wall, 5.0, full),
                    note=f"{cells * cells * 2000 / wall:.3g} lane-steps/s wall incl. starting "
                    f"the workers, packing the cells and their metrics, on {m.executor}; "
                    f"{cpu:.1f} CPU-s in all processes; {_load()}"))

    trials, samples = (200, 32) if full else (20, 17)
    setup = TuneSetup(p, box, unc.make_samples(p, box, samples), ("K", "B", "L", "M", "H", "J",
                      "m", "b"), (0.25, 4.0), "psmc2+aff", 4.0, trials, 0, 17)
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        data = run_tune(setup, Path(tmp), executor="auto", progress=False)
        wall = time.perf_counter() - t0
    rows.append(Row(SECTION, f"tune exp1-rubber, 8 gains, {samples} samples, {trials} trials",
                    wall, "s", target="<= 60 s (32 samples, 200 trials)",
                    status=_status(wall, 60.0, full),
                    note=f"incl. the 17-sample held-out check; best objective "
                    f"{data['best']['value']:.3g}; {_load()}"))
    return rows
