"""``robust.png``: each sample drawn over the two most influential parameters, coloured by
its label (the map's colours), one panel per variant; the nominal plant starred, the box's
corners as squares. With one parameter the vertical axis is the scenario's main error
(Exp. I's RMS force error, Exp. IV's path RMS)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from app.map.cells import LABELS
from app.map.figure import COLORS
from app.robust.compute import RobustResult
from controllers import LABELS as VARIANT_LABELS


def _axes_pair(result: RobustResult) -> list[int]:
    infl = result.influence()
    order = sorted(range(len(result.samples.names)),
                   key=lambda j: (-infl[result.samples.names[j]], j))
    return order[:2]


def plot_robust(result: RobustResult, path: str | Path, dpi: int = 110) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    s = result.samples
    pair = _axes_pair(result)
    variants = result.variants
    ncol = min(3, len(variants))
    nrow = -(-len(variants) // ncol)
    fig = Figure(figsize=(4.4 * ncol, 3.8 * nrow + 0.9))
    FigureCanvasAgg(fig)
    axes = fig.subplots(nrow, ncol, squeeze=False)
    kinds = np.array(s.kinds)
    key = "path_rms" if result.arm else "rms_err"
    for k, v in enumerate(variants):
        ax = axes[k // ncol][k % ncol]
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
    for k in range(len(variants), nrow * ncol):
        axes[k // ncol][k % ncol].set_visible(False)
    handles = [Patch(facecolor=COLORS[k], edgecolor="0.3", label=k) for k in LABELS]
    handles += [Line2D([], [], marker="*", ms=11, mfc="white", mec="k", ls="none",
                       label="nominal"),
                Line2D([], [], marker="s", ms=7, mfc="white", mec="k", ls="none",
                       label="corner of the box")]
    fig.legend(handles=handles, loc="lower center", ncol=len(handles), fontsize=8,
               frameon=False)
    fig.suptitle(f"{result.preset.name}: {len(s)} samples ({s.method}), "
                 f"{result.duration:g} s each", fontsize=10)
    fig.tight_layout(rect=(0, 0.07, 1, 0.95))
    fig.savefig(str(path), dpi=dpi)


def _label(result: RobustResult, name: str) -> str:
    from app.robust.uncertainty import unit

    return f"{name} [{unit(result.preset, name)}]"
