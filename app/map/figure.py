"""``map.png``: the labels as a heatmap, one panel per variant, the preset's point and the
border of the stable region drawn (matplotlib, the experiments' figure style).

Drawn with matplotlib's object API (``Figure`` + the Agg canvas, no ``pyplot``), so the
web app can render a map in a background thread: :func:`render_image` returns the same
panel as an RGB array, with the current gains and a picked cell marked.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from app.map.cells import LABELS
from app.map.compute import MapResult
from controllers import LABELS as VARIANT_LABELS

#: Label -> colour (stable green, bouncing orange, oscillating yellow, diverged dark red).
COLORS = {"stable": "#5a9e6f", "bouncing": "#e39b3b", "oscillating": "#e9d66b",
          "diverged": "#8c2d2d"}


def cell_edges(values, log: bool) -> np.ndarray:
    """Edges of the cells centred on ``values`` (geometric midpoints on a log axis)."""
    v = np.asarray(values, dtype=float)
    if log:
        lv = np.log(v)
        mid = 0.5 * (lv[1:] + lv[:-1])
        return np.exp(np.r_[lv[0] - (mid[0] - lv[0]), mid, lv[-1] + (lv[-1] - mid[-1])])
    mid = 0.5 * (v[1:] + v[:-1])
    return np.r_[v[0] - (mid[0] - v[0]), mid, v[-1] + (v[-1] - mid[-1])]


def border_segments(stable: np.ndarray, xe: np.ndarray, ye: np.ndarray) -> list:
    """Cell edges between a stable and a non-stable cell, as ((x0, y0), (x1, y1)) pairs."""
    segs = []
    ny, nx = stable.shape
    for iy in range(ny):
        for ix in range(nx - 1):
            if stable[iy, ix] != stable[iy, ix + 1]:
                segs.append(((xe[ix + 1], ye[iy]), (xe[ix + 1], ye[iy + 1])))
    for iy in range(ny - 1):
        for ix in range(nx):
            if stable[iy, ix] != stable[iy + 1, ix]:
                segs.append(((xe[ix], ye[iy + 1]), (xe[ix + 1], ye[iy + 1])))
    return segs


def _panel(ax, result: MapResult, variant: str, point=None, point_label: str | None = None,
           pick=None, fontsize: float = 8.0) -> None:
    """One variant's heatmap on ``ax``: labels, border, ``point`` (x, y) as a star filled
    with ``point_label``'s colour, and the ``pick`` (ix, iy) cell outlined."""
    from matplotlib.collections import LineCollection
    from matplotlib.colors import BoundaryNorm, ListedColormap
    from matplotlib.patches import Rectangle

    x, y = result.x, result.y
    xe, ye = cell_edges(x.values, x.log), cell_edges(y.values, y.log)
    cmap = ListedColormap([COLORS[k] for k in LABELS])
    norm = BoundaryNorm(np.arange(len(LABELS) + 1) - 0.5, len(LABELS))
    code = {k: i for i, k in enumerate(LABELS)}
    lab = result.labels[variant]
    grid = np.vectorize(lambda s: code.get(s, np.nan), otypes=[float])(lab)
    ax.pcolormesh(xe, ye, grid, cmap=cmap, norm=norm, shading="flat")
    segs = border_segments(lab == "stable", xe, ye)
    if segs:
        ax.add_collection(LineCollection(segs, colors="k", linewidths=1.4))
    if x.log:
        ax.set_xscale("log")
    if y.log:
        ax.set_yscale("log")
    ax.set_xlim(xe[0], xe[-1])
    ax.set_ylim(ye[0], ye[-1])
    if pick is not None:
        ix, iy = pick
        ax.add_patch(Rectangle((xe[ix], ye[iy]), xe[ix + 1] - xe[ix], ye[iy + 1] - ye[iy],
                               fill=False, ec="#1f4e9c", lw=2.2))
    if point is not None and point[0] is not None and point[1] is not None:
        px, py = point
        face = COLORS.get(point_label or "", "white")
        ax.plot([px], [py], marker="*", ms=15, mfc=face, mec="k", mew=1.3, clip_on=True,
                ls="none")
        if not (xe[0] <= px <= xe[-1] and ye[0] <= py <= ye[-1]):
            ax.text(0.02, 0.02, f"the point ({px:.4g}, {py:.4g}) is outside the map",
                    transform=ax.transAxes, fontsize=fontsize - 1, color="k")
    units = result.to_json()
    ax.set_xlabel(f"{x.name} [{units['x']['unit']}]", fontsize=fontsize)
    ax.set_ylabel(f"{y.name} [{units['y']['unit']}]", fontsize=fontsize)
    ax.tick_params(labelsize=fontsize - 1)


def _legend_handles(point_text: str) -> list:
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    handles = [Patch(facecolor=COLORS[k], edgecolor="0.3", label=k) for k in LABELS]
    handles.append(Line2D([], [], color="k", lw=1.4, label="border of the stable region"))
    handles.append(Line2D([], [], marker="*", ms=11, mfc="white", mec="k", ls="none",
                          label=point_text))
    return handles


def panel_grid(count: int) -> tuple[int, int]:
    """``(rows, columns)`` of a figure with one panel per variant: at most 3 a row."""
    ncol = min(3, count)
    return -(-count // ncol), ncol


def panel_axes(parent, count: int) -> list:
    """``count`` axes of a :func:`panel_grid` on ``parent`` (a matplotlib ``Figure`` or
    ``SubFigure``), row by row; the grid's unused cells are hidden."""
    nrow, ncol = panel_grid(count)
    axes = parent.subplots(nrow, ncol, squeeze=False).ravel()
    for ax in axes[count:]:
        ax.set_visible(False)
    return list(axes[:count])


def agg_figure(width: float, height: float, **kwargs):
    """A matplotlib ``Figure`` of ``width`` × ``height`` inches on the Agg canvas (no
    ``pyplot``: safe in a background thread)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), **kwargs)
    FigureCanvasAgg(fig)
    return fig


def plot_map(result: MapResult, path: str | Path, dpi: int = 110) -> None:
    """Write ``path`` (PNG): a panel per variant, labels coloured, border and preset marked."""
    variants = result.variants
    nrow, ncol = panel_grid(len(variants))
    fig = agg_figure(4.4 * ncol, 3.9 * nrow + 0.8)
    for ax, variant in zip(panel_axes(fig, len(variants)), variants):
        _panel(ax, result, variant, result.preset_point, result.point_labels.get(variant))
        n = result.counts(variant)
        title = (f"{VARIANT_LABELS.get(variant, variant)}: "
                 f"stable {100 * n['stable'] / result.labels[variant].size:.0f}%")
        if variant in result.point_labels:
            title += f"; the preset's point: {result.point_labels[variant]}"
        ax.set_title(title, fontsize=9, loc="left")
    handles = _legend_handles("the preset's point (filled with its label)")
    fig.legend(handles=handles, loc="lower center", ncol=len(handles) if ncol > 1 else 3,
               fontsize=7, frameon=False)
    fig.suptitle(f"Stability map: {result.preset.name}, {result.x.name} × {result.y.name}, "
                 f"{result.duration:g} s per cell", fontsize=10)
    fig.tight_layout(rect=(0, (0.06 if ncol > 1 else 0.12) / nrow, 1, 0.96))
    fig.savefig(path, dpi=dpi)


def render_image(result: MapResult, variant: str, point=None, point_label: str | None = None,
                 pick=None, width_px: int = 400, title: str = "") -> np.ndarray:
    """One variant's map as an RGB ``uint8`` array (for the web app's Map tab)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    dpi = 100
    fig = Figure(figsize=(width_px / dpi, 0.86 * width_px / dpi), dpi=dpi)
    canvas = FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    _panel(ax, result, variant, point, point_label, pick, fontsize=7.0)
    if title:
        ax.set_title(title, fontsize=7.5, loc="left")
    fig.legend(handles=_legend_handles("current gains"), loc="lower center", ncol=3,
               fontsize=6, frameon=False)
    fig.tight_layout(rect=(0, 0.13, 1, 1))
    canvas.draw()
    return np.asarray(canvas.buffer_rgba())[:, :, :3].copy()
