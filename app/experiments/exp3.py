"""Experiment III (Sec. V-D, Fig. 8): the experimenter moves the end-effector by hand.

No environment; a spring-damper hand (:class:`~plants.hand.HandParams` defaults: 1000 N/m,
30 N·s/m, capped at 100 N) follows ``±0.1 m`` at 1 Hz, faded in over the first 2 s
(:class:`~plants.hand.BackAndForth`), ``f_d = 0``, ``m = b = 1``, ``F = 20 N``.
PSMC2+AFF, PSMC+AFF and SPID+AFF (removing AFF made no difference in the paper).

Metrics after the fade-in (``t >= 2 s``): peak and RMS ``|f|`` (how hard the person had
to push), force roughness (RMS of df/dt), saturation fraction, ±F reversals, the
reaching -> sliding τ jump, and the stroke (peak-to-peak p) the robot actually made.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Sequence

import numpy as np

from app import metrics
from app.experiments.common import (
    DT,
    PAPER_GAINS,
    ConstantSchedule,
    ExperimentResult,
    columns,
    experiment_main,
    format_table,
    make_lane,
    run_1dof,
    save_figure,
)
from controllers import Gains
from plants.contact import NoContact
from plants.hand import BackAndForth, HandParams, SpringHand1D
from plants.joint1dof import Joint1DOFParams

NAME = "exp3"
DURATION = 6.0
QUICK_DURATION = 4.0
VARIANTS3 = ("psmc2+aff", "psmc+aff", "spid+aff")
VIRTUAL_OBJECT3 = (1.0, 1.0)
MOTION = BackAndForth(amplitude=0.1, frequency=1.0, fade_in=2.0, center=0.0)

COLUMNS = columns("peak_f", "rms_f", "roughness", "sat", "reversals", "max_jump", "stroke")


def run(
    duration: float = DURATION,
    quick: bool = False,
    progress: bool = True,
    variants: Sequence[str] = VARIANTS3,
    gains: Gains = PAPER_GAINS,
    plant: Joint1DOFParams | None = None,
    hand: HandParams | None = None,
    motion: BackAndForth = MOTION,
    dt: float = DT,
) -> ExperimentResult:
    """Run Experiment III; one group ``"hand"`` with a lane per scheme."""
    if quick:
        duration = QUICK_DURATION
    hand = hand if hand is not None else HandParams()
    lanes = [
        make_lane(
            v,
            gains,
            NoContact(),
            VIRTUAL_OBJECT3,
            motion.center,
            ConstantSchedule(0.0),
            plant_params=plant,
            hand=SpringHand1D(hand),
            dt=dt,
        )
        for v in variants
    ]
    trs = run_1dof(
        lanes,
        duration,
        dt,
        hand_motion=motion,
        record_extra=True,
        on_diverge="stop",
        progress=NAME if progress else False,
    )
    t_from = min(motion.fade_in, 0.5 * duration)
    rows = {tr.name: _metrics(tr, t_from) for tr in trs}
    for tr in trs:
        tr.extra["hand_target"] = np.array([motion.target(t) for t in tr.t]).reshape(-1, 1)
    table = format_table(
        f"Experiment III, hand {hand.stiffness:g} N/m, {hand.damping:g} N·s/m following "
        f"±{motion.amplitude:g} m at {motion.frequency:g} Hz; metrics for t >= {t_from:g} s "
        f"of {duration:g} s", rows, COLUMNS)
    params = {
        "duration": duration,
        "dt": dt,
        "metrics_from_t": t_from,
        "virtual_object": list(VIRTUAL_OBJECT3),
        "gains": {k: float(v) for k, v in gains.as_dict().items()},
        "hand": dataclasses.asdict(hand),
        "motion": dataclasses.asdict(motion),
        "plant": dataclasses.asdict(plant if plant is not None else Joint1DOFParams()),
    }
    return ExperimentResult(NAME, {"hand": trs}, {"hand": rows}, params, table)


def _metrics(tr, t_from: float) -> dict[str, float]:
    m = metrics.force_metrics(tr, t_from=t_from)
    sel = tr.t >= t_from
    m["stroke"] = float(np.ptp(tr.p[sel, 0])) if np.any(sel) else float("nan")
    m["diverged"] = float("diverged_at" in tr.extra)
    for k in ("lost", "rms_err", "bounces"):  # no environment: meaningless here
        m.pop(k, None)
    return m


def plot(result: ExperimentResult, path: Path) -> None:
    """Fig. 8: p-f loops (top) and f, τ against time (bottom), one column per scheme."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    trs = result.traces["hand"]
    t_from = result.params["metrics_from_t"]
    fmax = max(float(np.nanmax(np.abs(tr.f))) for tr in trs)
    flim = max(25.0, 1.1 * fmax)
    fig, axes = plt.subplots(2, len(trs), figsize=(4.6 * len(trs), 6.6), squeeze=False)
    for j, tr in enumerate(trs):
        m = result.metrics["hand"][tr.name]
        sel = tr.t >= t_from
        ax = axes[0][j]
        ax.plot(tr.p[sel, 0], tr.f[sel, 0], color="k", lw=0.7)
        ax.set_xlabel("p [m]")
        ax.set_ylabel("f [N]")
        ax.set_xlim(-0.2, 0.2)
        ax.set_ylim(-flim, flim)
        ax.axhline(0.0, color="0.85", lw=0.5)
        ax.set_title(
            f"{tr.name}\npeak |f| {m['peak_f']:.0f} N, rms {m['rms_f']:.1f} N, "
            f"stroke {m['stroke']:.2f} m",
            fontsize=9,
        )
        ax = axes[1][j]
        ax.plot(tr.t, tr.tau[:, 0], color="0.6", lw=0.8, label="τ")
        ax.plot(tr.t, tr.f[:, 0], color="k", lw=0.8, label="f")
        ax.axvline(t_from, color="0.85", lw=0.8, ls="--")
        ax.set_ylim(-flim, flim)
        ax.set_xlabel("t [s]")
        ax.set_ylabel("N")
        ax.legend(fontsize=7, loc="upper left", ncol=2)
        ax.set_title(
            f"roughness {m['roughness']:.0f} N/s, saturated {100 * m['sat']:.0f}%",
            fontsize=8,
            loc="left",
        )
    save_figure(fig, path, "Experiment III (Fig. 8): end-effector moved by a spring-damper hand "
                "at 1 Hz; p-f loops after the fade-in (top), f (black) and τ (gray) (bottom)",
                top=0.95)


main = experiment_main(NAME, "Experiment III: moving the end-effector by hand (Fig. 8).",
                       DURATION, run, plot, plant_options=True)


if __name__ == "__main__":
    raise SystemExit(main())
