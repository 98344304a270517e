"""``robust.png``: each sample drawn over the two most influential parameters, coloured by
its label (the map's colours), one panel per variant; the nominal plant starred, the box's
corners as squares. With one parameter the vertical axis is the scenario's main error
(Exp. I's RMS force error, Exp. IV's path RMS)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from app.map.cells import LABELS
from app.map.figure import COLORS, agg_figure, panel_axes, panel_grid
from app.robust.compute import RobustResult
from app.robust.linear import bode
from app.robust.uncertainty import unit
from controllers import LABELS as VARIANT_LABELS


def _axes_pair(result: RobustResult) -> list[int]:
    infl = result.influence()
    order = sorted(range(len(result.samples.names)),
                   key=lambda j: (-infl[result.samples.names[j]], j))
    return order[:2]


def plot_robust(result: RobustResult, path: str | Path, dpi: int = 110) -> None:
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    s = result.samples
    pair = _axes_pair(result)
    variants = result.variants
    nrow, ncol = panel_grid(len(variants))
    lin = result.linear is not None
    fig = agg_figure(4.4 * max(ncol, 2), 3.8 * nrow + 0.9 + (3.4 if lin else 0.0))
    if lin:
        top, bottom = fig.subfigures(2, 1, height_ratios=(3.8 * nrow + 0.9, 3.4))
        _bode_row(bottom, result)
    else:
        top = fig
    kinds = np.array(s.kinds)
    key = "path_rms" if result.arm else "rms_err"
    for ax, v in zip(panel_axes(top, len(variants)), variants):
        x = s.values[:, pair[0]]
        if len(pair) > 1:
            y = s.values[:, pair[1]]
            ylabel = _label(result, s.names[pair[1]])
        else:
            y = np.asarray(result.metrics[v][key], float)
            y = np.where(np.isfinite(y), y, np.nanmax(np.r_[y[np.isfinite(y)], 1.0]) * 2)
            ylabel = f"{key} [{'m' if result.arm else 'N'}] (diverged drawn at the top)"
        col = [COLORS.get(lab, "white") for lab in result.labels[v]]
        for kind, marker, size in (("lhs", "o", 28), ("grid", "o", 28), ("corner", "s", 42)):
            sel = kinds == kind
            if np.any(sel):
                ax.scatter(x[sel], y[sel], c=[c for c, ok in zip(col, sel) if ok],
                           marker=marker, s=size, edgecolors="0.25", linewidths=0.6)
        ax.plot([x[0]], [y[0]], marker="*", ms=15, mfc=col[0], mec="k", mew=1.3, ls="none")
        frac = result.fraction(v)
        ax.set_title(f"{VARIANT_LABELS.get(v, v)}: stable {100 * frac['stable']:.0f}%",
                     fontsize=9)
        ax.set_xlabel(_label(result, s.names[pair[0]]), fontsize=8)
        ax.set_ylabel(ylabel, fontsize=8)
        ax.tick_params(labelsize=7)
    handles = [Patch(facecolor=COLORS[k], edgecolor="0.3", label=k) for k in LABELS]
    handles += [Line2D([], [], marker="*", ms=11, mfc="white", mec="k", ls="none",
                       label="nominal"),
                Line2D([], [], marker="s", ms=7, mfc="white", mec="k", ls="none",
                       label="corner of the box")]
    top.legend(handles=handles, loc="lower center", ncol=len(handles), fontsize=8,
               frameon=False)
    top.suptitle(f"{result.preset.name}: {len(s)} samples ({s.method}), "
                 f"{result.duration:g} s each", fontsize=10)
    if not lin:
        fig.tight_layout(rect=(0, 0.07, 1, 0.95))
    else:
        top.subplots_adjust(left=0.07, right=0.98, bottom=0.16, top=0.88, hspace=0.45,
                            wspace=0.3)
    fig.savefig(str(path), dpi=dpi)


def _bode_row(sub, result: RobustResult) -> None:
    """Bode plot of the first variant's main linear loop, the nominal thick, the samples
    thin, coloured by the nonlinear label; margins in the title."""
    v = result.variants[0]
    omega = np.logspace(-1, np.log10(np.pi / result.preset.dt) - 0.01, 300)
    name, mag, ph = bode(result.sample_presets(), v, omega)
    ax_m, ax_p = sub.subplots(1, 2)
    for i in range(len(mag) - 1, -1, -1):
        c = COLORS.get(result.labels[v][i], "0.5")
        lw, alpha = (2.4, 1.0) if i == 0 else (0.7, 0.6)
        ax_m.semilogx(omega, 20 * np.log10(mag[i]), color="k" if i == 0 else c, lw=lw,
                      alpha=alpha)
        ax_p.semilogx(omega, ph[i], color="k" if i == 0 else c, lw=lw, alpha=alpha)
    ax_m.axhline(0.0, color="0.3", lw=0.8, ls="--")
    ax_p.axhline(-180.0, color="0.3", lw=0.8, ls="--")
    lin = result.linear[v]
    loop = "contact" if np.isfinite(lin["contact_pm_deg"][0]) else "servo"
    ax_m.set_title(f"linear {name} loop (unsaturated (36) = PID + AFF), "
                   f"{VARIANT_LABELS.get(v, v)}: nominal black", fontsize=8)
    ax_p.set_title(f"nominal GM {lin[loop + '_gm_db'][0]:.1f} dB, PM "
                   f"{lin[loop + '_pm_deg'][0]:.1f}°; linear-stable "
                   f"{100 * result.linear_fraction(v):.0f}% vs nonlinear stable "
                   f"{100 * result.fraction(v)['stable']:.0f}%", fontsize=8)
    ax_m.set_ylabel("|L| [dB]", fontsize=8)
    ax_p.set_ylabel("phase [deg]", fontsize=8)
    for ax in (ax_m, ax_p):
        ax.set_xlabel("ω [rad/s]", fontsize=8)
        ax.tick_params(labelsize=7)
    sub.subplots_adjust(left=0.07, right=0.98, bottom=0.17, top=0.88, wspace=0.25)


def _label(result: RobustResult, name: str) -> str:
    return f"{name} [{unit(result.preset, name)}]"
