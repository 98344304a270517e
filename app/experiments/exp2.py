"""Experiment II (Sec. V-C, Fig. 7): pushing after a collision.

The robot starts at rest 0.01 m from the surface with ``f_d = -5 N`` (docs/errata.md: the
paper's "5 N" pushes toward the environment). PSMC2+AFF with M swept over 0, 5, 10 kg
(J = 0.04 s²) and J swept over 0, 0.02, 0.04 s² (M = 10 kg), on both environments.

Metrics from the first contact on: ``bounces`` (contact -> no-contact transitions),
``lost`` (fraction of time out of contact), ``osc`` (RMS of ``f - f_d``: the size of
the oscillation around the target), ``peak_f`` and ``settled_std`` (std of f over the
last second).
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
    ConstantSchedule,
    ExperimentResult,
    columns,
    experiment_main,
    make_environment,
    make_lane,
    run_groups,
    save_figure,
)
from controllers import Gains
from plants.joint1dof import Joint1DOFParams

NAME = "exp2"
DURATION = 3.0
QUICK_DURATION = 1.5
START_GAP = 0.01
F_D = -5.0
M_VALUES = (0.0, 5.0, 10.0)
J_VALUES = (0.0, 0.02, 0.04)

COLUMNS = columns("t_contact", "bounces", "lost", "osc", "peak_f", "settled_std", "sat")


def sweeps(gains: Gains = PAPER_GAINS) -> dict[str, list[tuple[str, Gains]]]:
    """The two sweeps of Fig. 7: ``{"M": [(label, gains), ...], "J": [...]}``."""
    return {
        "M": [(f"M = {m:g}", gains.replace(M=m)) for m in M_VALUES],
        "J": [(f"J = {j:g}", gains.replace(J=j)) for j in J_VALUES],
    }


def run(
    duration: float = DURATION,
    quick: bool = False,
    progress: bool = True,
    environments: Sequence[str] = ("pole", "rubber"),
    gains: Gains = PAPER_GAINS,
    plant: Joint1DOFParams | None = None,
    start_gap: float = START_GAP,
    dt: float = DT,
) -> ExperimentResult:
    """Run Experiment II; groups are ``"<env>/M"`` and ``"<env>/J"``, lanes the swept values."""
    if quick:
        duration = QUICK_DURATION
    sw = sweeps(gains)
    groups = {}
    for env_name in environments:
        env = make_environment(env_name)
        p0 = env.surface + start_gap
        for sweep, items in sw.items():
            groups[f"{env_name}/{sweep}"] = [
                make_lane(
                    "psmc2+aff",
                    g,
                    env,
                    VIRTUAL_OBJECT[env_name],
                    p0,
                    ConstantSchedule(F_D),
                    name=label,
                    plant_params=plant,
                    dt=dt,
                )
                for label, g in items
            ]

    def title(group: str) -> str:
        env_name, sweep = group.split("/")
        m, b = VIRTUAL_OBJECT[env_name]
        return (f"Experiment II, {ENV_LABELS[env_name]} (m = {m:g}, b = {b:g}), PSMC2+AFF, "
                f"{sweep} sweep, {duration:g} s")

    traces, all_metrics, tables = run_groups(NAME, groups, duration, dt, progress, _metrics,
                                             title, COLUMNS)

    params = {
        "duration": duration,
        "dt": dt,
        "f_d": F_D,
        "start_gap": start_gap,
        "M_values": list(M_VALUES),
        "J_values": list(J_VALUES),
        "gains": {k: float(v) for k, v in gains.as_dict().items()},
        "virtual_object": {e: list(VIRTUAL_OBJECT[e]) for e in environments},
        "plant": dataclasses.asdict(plant if plant is not None else Joint1DOFParams()),
    }
    return ExperimentResult(NAME, traces, all_metrics, params, tables)


def _metrics(tr) -> dict[str, float]:
    f = tr.f[:, 0]
    k0 = metrics.first_contact_index(f)
    if k0 is None:
        return {
            "t_contact": float("nan"),
            "bounces": 0.0,
            "lost": float("nan"),
            "osc": float("nan"),
            "peak_f": metrics.peak_abs(f),
            "settled_std": float("nan"),
            "sat": metrics.saturation_fraction(tr.saturated),
        }
    after = slice(k0, None)
    dt = float(tr.t[1] - tr.t[0])
    last = max(k0, len(f) - int(round(1.0 / dt)))
    return {
        "t_contact": float(tr.t[k0]),
        "bounces": float(metrics.bounce_count(f[after])),
        "lost": float(np.mean(f[after] >= 0.0)),
        "osc": metrics.rms(f[after] - tr.f_d[after, 0]),
        "peak_f": metrics.peak_abs(f),
        "settled_std": float(np.std(f[last:])),
        "sat": metrics.saturation_fraction(tr.saturated[after]),
        "diverged": float("diverged_at" in tr.extra),
    }


def plot(result: ExperimentResult, path: Path) -> None:
    """Fig. 7: f for the M sweep (top) and the J sweep (bottom), per environment (columns)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    envs = sorted({g.split("/")[0] for g in result.traces}, key=["pole", "rubber"].index)
    fig, axes = plt.subplots(2, len(envs), figsize=(6.0 * len(envs), 6.4), squeeze=False)
    styles = [
        dict(color="k", lw=1.0, ls=":"),
        dict(color="0.45", lw=1.0, ls="--"),
        dict(color="k", lw=1.2, ls="-"),
    ]
    for j, env in enumerate(envs):
        for i, sweep in enumerate(("M", "J")):
            ax = axes[i][j]
            group = f"{env}/{sweep}"
            lo = 0.0
            for tr, st in zip(result.traces.get(group, []), styles):
                m = result.metrics[group][tr.name]
                ax.plot(
                    tr.t,
                    tr.f[:, 0],
                    label=f"{tr.name}: {m['bounces']:.0f} bounces, osc {m['osc']:.1f} N",
                    **st,
                )
                lo = min(lo, float(np.nanmin(tr.f[:, 0])))
            ax.axhline(F_D, color="0.7", lw=3.0, zorder=0, label="$f_d$")
            ax.axhline(0.0, color="0.85", lw=0.5, zorder=0)
            ax.set_ylim(max(lo * 1.05, -60.0) - 1.0, 5.0)
            if lo < -60.0:
                ax.text(
                    0.99,
                    0.03,
                    f"min f = {lo:.0f} N (clipped)",
                    transform=ax.transAxes,
                    ha="right",
                    fontsize=7,
                    color="firebrick",
                )
            ax.set_title(f"{ENV_LABELS[env]}: {sweep} sweep (PSMC2+AFF)", fontsize=9, loc="left")
            ax.set_xlabel("t [s]")
            ax.set_ylabel("f [N]")
            ax.legend(fontsize=7, loc="lower right" if lo > -60 else "center right")
    save_figure(fig, path, "Experiment II (Fig. 7): measured force after a collision from "
                f"0.01 m, $f_d$ = {F_D:g} N", top=0.96)


main = experiment_main(NAME, "Experiment II: pushing after a collision; M and J sweeps (Fig. 7).",
                       DURATION, run, plot, plant_options=True)


if __name__ == "__main__":
    raise SystemExit(main())
