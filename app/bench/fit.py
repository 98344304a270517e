"""``psmc-tuner bench`` section "fit": ``psmc-tuner fit`` on 60 s logs (1-DOF and UR5).

Each log is recorded by :mod:`app.logs.record` from a plant whose parameters differ from
the preset's (the fit's prior), with noise, a one-sample lag and Stribeck friction (the
acceptance tests' logs), then fitted with the delay estimated. The figure is the fit's wall
time (resampling, the plant's terms along the log, the delay scan, least squares and the
Jacobian's σ; not the recording), with the process's CPU time in the note. ``--quick`` fits
12 s logs instead (no target then).
"""

from __future__ import annotations

import time

from app.bench.runner import BenchContext, Row, register

_TRUE = {
    "exp1-pole": {"mass": 7.3, "coulomb": 8.0, "viscous": 6.5},
    "default": {"rotor_inertia": (5e-4, 7e-4, 5.5e-4, 9e-5, 7e-5, 6e-5),
                "coulomb": (3.6, 5.0, 2.4, 0.8, 1.2, 0.9),
                "viscous": (1.5, 2.0, 1.2, 0.3, 0.25, 0.2)},
}


def _one(preset_name: str, duration: float, target_s: float, quick: bool, label: str) -> Row:
    from app.io.presets import load_preset
    from app.logs.fit import fit, prepare
    from app.logs.record import RecordOptions, record

    prior = load_preset(preset_name)
    truth = prior.replace(plant={**prior.plant, **_TRUE[preset_name]})
    arm = prior.plant["kind"] == "arm"
    log = record(truth, RecordOptions(duration=duration, noise_q=1e-5, noise_v=1e-3, delay=1,
                                      stribeck=(1.5, 0.02 if arm else 0.01)))
    names = ["rotor_inertia" if arm else "mass", "coulomb", "viscous"]
    w0, c0 = time.perf_counter(), time.process_time()
    res = fit(prepare(log, prior), names)
    wall, cpu = time.perf_counter() - w0, time.process_time() - c0
    est = res.estimate[names[0]][0]
    note = f"CPU {cpu:.1f} s; {res.n_windows} windows, delay {res.delay}; {names[0]}[0] {est:.4g}"
    if quick or duration != 60.0:
        return Row("fit", f"{label}, {duration:g} s log (--quick)", wall, "s", note=note)
    return Row("fit", f"{label}, {duration:g} s log", wall, "s", target=f"<= {target_s:g} s",
               status="PASS" if wall <= target_s else "MISS", note=note)


@register
def fit_section(ctx: BenchContext) -> list[Row]:
    duration = max(2.0, (12.0 if ctx.quick else 60.0) * ctx.scale)
    return [
        _one("exp1-pole", duration, 10.0, ctx.quick, "1-DOF mass, coulomb, viscous"),
        _one("default", duration, 60.0, ctx.quick, "UR5 rotor inertia, coulomb, viscous x6"),
    ]
