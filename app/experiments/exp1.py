"""Experiment I (Sec. V-B, Fig. 5 and 6): pushing with a desired force that switches.

The robot starts in light contact (1 N, as presets/exp1-*.toml) with the environment;
``f_d`` switches between -8 N and -3 N every 0.5 s (starting at -8 N). Both environments
(the aluminium pole with m = b = 5, the rubber sheet with m = b = 1), all six schemes,
the gains of Sec. V-A.

Metrics (``app.metrics``): RMS force error after the first switch, fraction of time out
of contact while ``f_d < 0``, saturation fraction, ±F reversals, the largest τ jump at a
reaching -> sliding transition, and force roughness.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Sequence

import numpy as np

from app import metrics
from app.experiments.common import (
    DT,
    ENV_LABELS,
    PAPER_GAINS,
    VIRTUAL_OBJECT,
    ExperimentResult,
    SquareSchedule,
    columns,
    contact_position,
    experiment_main,
    make_environment,
    make_lane,
    run_groups,
    save_figure,
)
from controllers import LABELS, VARIANTS, Gains
from plants.joint1dof import Joint1DOFParams

NAME = "exp1"
DURATION = 4.0
QUICK_DURATION = 1.5
#: Contact force [N] of the "light initial contact".
INITIAL_FORCE = 1.0
SWITCH_PERIOD = 0.5
F_D_VALUES = (-8.0, -3.0)

COLUMNS = columns("rms_err", "lost", "sat", "reversals", "max_jump", "roughness", "peak_f")


def run(
    duration: float = DURATION,
    quick: bool = False,
    progress: bool = True,
    environments: Sequence[str] = ("pole", "rubber"),
    variants: Sequence[str] = VARIANTS,
    gains: Gains = PAPER_GAINS,
    plant: Joint1DOFParams | None = None,
    initial_force: float = INITIAL_FORCE,
    dt: float = DT,
) -> ExperimentResult:
    """Run Experiment I; returns traces and metrics per environment and scheme.

    Args:
        duration: simulated seconds per run.
        quick: use 1.5 s instead of ``duration`` (smoke test).
        progress: show a progress bar.
        environments: any of ``"pole"``, ``"rubber"``.
        variants: schemes to run (default all six).
        gains: servo gains (the schemes force their M/J zeros).
        plant: 1-DOF plant parameters (default :class:`Joint1DOFParams()`).
        initial_force: contact force [N] at the start (light contact).
        dt: sample time [s].
    """
    if quick:
        duration = QUICK_DURATION
    f_d = SquareSchedule(F_D_VALUES[0], F_D_VALUES[1], SWITCH_PERIOD)
    groups = {}
    for env_name in environments:
        env = make_environment(env_name)
        p0 = contact_position(env, initial_force)
        groups[env_name] = [
            make_lane(v, gains, env, VIRTUAL_OBJECT[env_name], p0, f_d, plant_params=plant, dt=dt)
            for v in variants
        ]

    def title(env_name: str) -> str:
        m, b = VIRTUAL_OBJECT[env_name]
        return (f"Experiment I, {ENV_LABELS[env_name]} (m = {m:g} kg, b = {b:g} N·s/m), "
                f"{duration:g} s; rms err after t = {SWITCH_PERIOD:g} s")

    traces, all_metrics, table = run_groups(
        NAME, groups, duration, dt, progress, lambda tr: lane_metrics(tr, t_switch=SWITCH_PERIOD),
        title, COLUMNS)
    params = {
        "duration": duration,
        "dt": dt,
        "initial_force": initial_force,
        "f_d": list(F_D_VALUES),
        "switch_period": SWITCH_PERIOD,
        "gains": {k: float(v) for k, v in gains.as_dict().items()},
        "virtual_object": {e: list(VIRTUAL_OBJECT[e]) for e in environments},
        "plant": _plant_dict(plant),
    }
    return ExperimentResult(NAME, traces, all_metrics, params, table)


def _plant_dict(plant: Joint1DOFParams | None) -> dict:
    return dataclasses.asdict(plant if plant is not None else Joint1DOFParams())


def lane_metrics(tr, t_switch: float = SWITCH_PERIOD) -> dict[str, float]:
    """Exp. I's metrics of one lane: :func:`app.metrics.force_metrics` over the whole run,
    ``rms_err`` over ``t >= t_switch`` (after the first switch), ``diverged`` 0 or 1.

    The stability map (:mod:`app.map`) computes its cells with this same function."""
    m = metrics.force_metrics(tr)
    m["rms_err"] = metrics.rms_force_error(tr.t, tr.f, tr.f_d, t_switch)
    m["diverged"] = float("diverged_at" in tr.extra)
    return m


def plot(result: ExperimentResult, path: Path) -> None:
    """Fig. 5 (grid: schemes × environments; f, τ, f_d) and Fig. 6 (zoom) next to it.

    The zoom goes to ``<stem>-fig6.png``.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    envs = list(result.traces)
    names = [tr.name for tr in result.traces[envs[0]]]
    fig, axes = plt.subplots(
        len(names),
        len(envs),
        figsize=(5.2 * len(envs), 1.45 * len(names) + 1.0),
        sharex=True,
        squeeze=False,
    )
    for j, env in enumerate(envs):
        for i, tr in enumerate(result.traces[env]):
            ax = axes[i][j]
            ax.plot(tr.t, tr.f_d[:, 0], color="0.6", lw=3.0, label="$f_d$")
            ax.plot(tr.t, tr.tau[:, 0], color="0.55", lw=0.7, label="τ")
            ax.plot(tr.t, tr.f[:, 0], color="k", lw=0.8, label="f")
            ax.axhline(0.0, color="0.8", lw=0.5)
            lo = np.nanmin(tr.f[:, 0])
            ax.set_ylim(-30, 25)
            if lo < -30:
                ax.text(
                    0.99,
                    0.04,
                    f"min f = {lo:.0f} N",
                    transform=ax.transAxes,
                    ha="right",
                    va="bottom",
                    fontsize=7,
                    color="firebrick",
                )
            if "diverged_at" in tr.extra:
                ax.text(
                    0.5,
                    0.5,
                    f"diverged at {tr.extra['diverged_at']:.2f} s",
                    transform=ax.transAxes,
                    ha="center",
                    color="firebrick",
                )
            m = result.metrics[env][tr.name]
            ax.set_title(
                f"{tr.name}: rms err {m['rms_err']:.2f} N, lost {100 * m['lost']:.0f}%",
                fontsize=8,
                loc="left",
            )
            if j == 0:
                ax.set_ylabel("N", fontsize=8)
            ax.tick_params(labelsize=7)
        axes[0][j].annotate(
            ENV_LABELS[env],
            xy=(0.5, 1.35),
            xycoords="axes fraction",
            ha="center",
            fontsize=11,
            weight="bold",
        )
        axes[-1][j].set_xlabel("t [s]")
    axes[0][0].legend(loc="upper right", fontsize=7, ncol=3)
    save_figure(fig, path, "Experiment I (Fig. 5): measured force f (black), actuator force τ "
                "(gray), desired force $f_d$ (gray thick)", top=0.97)
    _plot_zoom(result, Path(path).with_name(Path(path).stem + "-fig6.png"))


def _plot_zoom(result: ExperimentResult, path: Path) -> None:
    """Fig. 6: τ of PSMC2+AFF and PSMC+AFF on the rubber, reaching -> sliding circled."""
    import matplotlib.pyplot as plt

    env = "rubber" if "rubber" in result.traces else next(iter(result.traces))
    pick = [tr for tr in result.traces[env] if tr.name in (LABELS["psmc2+aff"], LABELS["psmc+aff"])]
    if not pick:
        return
    t_end = float(result.traces[env][0].t[-1])
    t0, t1 = 0.0, min(t_end, 1.6)
    fig, axes = plt.subplots(
        len(pick), 1, figsize=(8, 2.4 * len(pick) + 0.6), sharex=True, squeeze=False
    )
    for ax, tr, color in zip(axes[:, 0], pick, ("tab:blue", "tab:red")):
        m = (tr.t >= t0) & (tr.t <= t1)
        ax.plot(tr.t[m], tr.f_d[m, 0], color="0.6", lw=3.0, label="$f_d$")
        ax.plot(tr.t[m], tr.tau[m, 0], color=color, lw=1.0, label="τ")
        s = tr.saturated[:, 0]
        k = np.flatnonzero(s[:-1] & ~s[1:])
        k = k[(tr.t[k] >= t0) & (tr.t[k] <= t1)]
        ax.scatter(
            tr.t[k],
            tr.tau[k, 0],
            s=160,
            facecolors="none",
            edgecolors="0.5",
            lw=1.5,
            label="reaching → sliding",
        )
        mj = result.metrics[env][tr.name]["max_jump"]
        ax.set_title(
            f"{tr.name} on the {ENV_LABELS[env]}: largest τ jump at reaching → sliding {mj:.2f} N",
            fontsize=9,
            loc="left",
        )
        ax.set_ylabel("N")
        ax.set_ylim(-23, 23)
        ax.legend(loc="upper right", fontsize=7, ncol=3)
    axes[-1, 0].set_xlabel("t [s]")
    save_figure(fig, path, "Experiment I (Fig. 6): actuator force at transitions", top=0.96)


main = experiment_main(NAME, "Experiment I: pushing with a switching desired force (Fig. 5, 6).",
                       DURATION, run, plot, plant_options=True)


if __name__ == "__main__":
    raise SystemExit(main())
