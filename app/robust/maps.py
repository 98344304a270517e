"""Robust maps: ``psmc-tuner map ... --vary NAME:LO:HI [--samples N]``.

Every cell of the map is run on every sample of the box (the nominal, the corners and a
Latin hypercube, :func:`app.robust.uncertainty.make_samples`): the sample's values are set
first, then the cell's two axis values (an axis and a ``--vary`` cannot name the same
parameter). A cell's colour is the **fraction of its samples that are stable**; the
border of the cells stable on 100 % of the samples is drawn, and the preset's point
starred (filled with that fraction's colour).

``map.json`` is the plain map's format for the nominal sample (``labels``, ``metrics``,
``preset_point``: exactly the map without ``--vary``, since the nominal is the preset's own
plant) plus ``robust: {samples, names, box, fraction, worst_label}`` (grids of len(y) rows
of len(x); per variant under ``maps`` with several variants) and
``preset_point.robust: {variant: {fraction, worst_label}}``.
"""

from __future__ import annotations

import dataclasses
import math
import time
from pathlib import Path

import numpy as np

from app.io.presets import Preset, parse_preset, preset_to_toml
from app.map import axes as axes_mod
from app.map.axes import Axis, apply
from app.map.compute import DEFAULT_DURATION_1DOF, DEFAULT_DURATION_ARM, MapResult
from app.map.executors import Progress, executor_for
from app.map.figure import agg_figure, border_segments, cell_edges, panel_axes, panel_grid
from app.map.outputs import write_outputs
from app.robust import uncertainty as unc
from app.robust.compute import (
    SEVERITY,
    run_presets,
    sample_preset,
)
from controllers import LABELS as VARIANT_LABELS

#: An axis name and the [uncertainty] name it collides with.
SAME = {"mass": "mass", "friction": "coulomb", "stiffness": "stiffness"}
LANES_PER_CHUNK = 64  #: 1-DOF: cells × samples run in one compiled call


@dataclasses.dataclass(frozen=True)
class RobustMapChunk:
    preset_toml: str
    variant: str
    x_name: str
    y_name: str
    cells: tuple  # ((row, col, x value, y value), ...)
    names: tuple
    rows: tuple  # sample values
    duration: float


def check_axes(x: Axis, y: Axis, box: dict) -> None:
    for axis in (x, y):
        if SAME.get(axis.name) in box:
            raise unc.UncertaintyError(f"axis {axis.name} and --vary {SAME[axis.name]} set the "
                                       "same parameter; vary another one")


def run_cells(chunk: RobustMapChunk) -> dict:
    """``{"cells": [(row, col)], "labels": [[per sample]], "metrics0": {key: [...]}}``."""
    base = parse_preset(chunk.preset_toml, source="<robust map preset>")
    presets = []
    for _, _, xv, yv in chunk.cells:
        for values in chunk.rows:
            sp = sample_preset(chunk.preset_toml, chunk.names, values)
            presets.append(apply(sp, {chunk.x_name: xv, chunk.y_name: yv}))
    rows = run_presets(presets, chunk.variant, chunk.duration, base.plant.get("kind") == "arm")
    n = len(chunk.rows)
    labels = [[lab for lab, _ in rows[i * n:(i + 1) * n]] for i in range(len(chunk.cells))]
    keys = list(rows[0][1]) if rows else []
    metrics0 = {k: [float(rows[i * n][1][k]) for i in range(len(chunk.cells))] for k in keys}
    return {"cells": [(c[0], c[1]) for c in chunk.cells], "labels": labels,
            "metrics0": metrics0}


@dataclasses.dataclass
class RobustMap:
    """The nominal map (:class:`MapResult`) and, per variant, the robust grids."""

    result: MapResult
    samples: unc.Samples
    box: dict
    fraction: dict  # variant -> (ny, nx) float
    worst: dict  # variant -> (ny, nx) str
    point: dict  # variant -> (fraction, worst label)

    def to_json(self) -> dict:
        out = self.result.to_json()

        def one(v):
            return {"fraction": self.fraction[v].tolist(),
                    "worst_label": [list(r) for r in self.worst[v].tolist()]}

        rob = {"samples": len(self.samples), "names": list(self.samples.names),
               "box": {k: list(v) for k, v in self.box.items()},
               "kinds": list(self.samples.kinds), "seed": self.samples.seed}
        if len(self.result.variants) == 1:
            rob.update(one(self.result.variants[0]))
        else:
            rob["maps"] = {v: one(v) for v in self.result.variants}
        out["robust"] = rob
        if self.point:
            out["preset_point"]["robust"] = {v: {"fraction": f, "worst_label": w}
                                             for v, (f, w) in self.point.items()}
        return out


def compute_robust_map(preset: Preset, x: Axis, y: Axis, variants, duration, box: dict,
                       samples: unc.Samples, executor="local", scheduler=None, workers=None,
                       progress=False) -> RobustMap:
    check_axes(x, y, box)
    arm = axes_mod.is_arm(preset)
    if duration is None:
        duration = DEFAULT_DURATION_ARM if arm else DEFAULT_DURATION_1DOF
    t0 = time.perf_counter()
    text = preset_to_toml(preset)
    rows = tuple(tuple(float(v) for v in r) for r in samples.values)
    cells = [(iy, ix, xv, yv) for iy, yv in enumerate(y.values) for ix, xv in enumerate(x.values)]
    px, py = axes_mod.preset_value(preset, x.name), axes_mod.preset_value(preset, y.name)
    if px is not None and py is not None:
        cells.append((-1, -1, px, py))
    size = 1 if arm else max(1, LANES_PER_CHUNK // len(rows))
    tasks = [RobustMapChunk(text, v, x.name, y.name, tuple(cells[k:k + size]), samples.names,
                            rows, float(duration))
             for v in variants for k in range(0, len(cells), size)]
    total = sum(len(t.cells) for t in tasks)
    shape = (y.count, x.count)
    labels = {v: np.full(shape, "", dtype=object) for v in variants}
    metrics: dict = {v: {} for v in variants}
    fraction = {v: np.full(shape, math.nan) for v in variants}
    worst = {v: np.full(shape, "", dtype=object) for v in variants}
    point_labels, point_metrics, point = {}, {}, {}
    with executor_for(executor, scheduler, workers) as ex, \
            Progress(progress, total, desc=f"robust map {x.name}×{y.name}", unit="cell") as prog:
        for i, res in ex.run(run_cells, tasks):
            v = tasks[i].variant
            for j, (iy, ix) in enumerate(res["cells"]):
                labs = res["labels"][j]
                frac = sum(1 for lab in labs if lab == "stable") / len(labs)
                bad = max(labs, key=lambda lab: SEVERITY[lab])
                m0 = {k: vals[j] for k, vals in res["metrics0"].items()}
                if iy < 0:
                    point_labels[v], point_metrics[v], point[v] = labs[0], m0, (frac, bad)
                    continue
                labels[v][iy, ix] = labs[0]
                fraction[v][iy, ix] = frac
                worst[v][iy, ix] = bad
                for key, val in m0.items():
                    metrics[v].setdefault(key, np.full(shape, math.nan))[iy, ix] = val
            prog.add(len(res["cells"]))
    result = MapResult(preset, x, y, tuple(variants), float(duration),
                       {v: a.astype(str) for v, a in labels.items()}, metrics,
                       time.perf_counter() - t0, getattr(ex, "name", "custom"),
                       point_labels, point_metrics)
    return RobustMap(result, samples, dict(box), fraction,
                     {v: a.astype(str) for v, a in worst.items()}, point)


def plot_robust_map(rmap: RobustMap, path: str | Path, dpi: int = 110) -> None:
    """Each variant: the fraction of stable samples per cell, the 100 % border, the star."""
    from matplotlib.collections import LineCollection

    res = rmap.result
    variants = res.variants
    nrow, ncol = panel_grid(len(variants))
    fig = agg_figure(4.6 * ncol, 3.9 * nrow + 0.6)
    axes = panel_axes(fig, len(variants))
    xe, ye = cell_edges(res.x.values, res.x.log), cell_edges(res.y.values, res.y.log)
    units = res.to_json()
    mesh = None
    for ax, v in zip(axes, variants):
        frac = rmap.fraction[v]
        mesh = ax.pcolormesh(xe, ye, frac, cmap="RdYlGn", vmin=0.0, vmax=1.0, shading="flat")
        segs = border_segments(frac >= 1.0, xe, ye)
        if segs:
            ax.add_collection(LineCollection(segs, colors="k", linewidths=1.4))
        if res.x.log:
            ax.set_xscale("log")
        if res.y.log:
            ax.set_yscale("log")
        ax.set_xlim(xe[0], xe[-1])
        ax.set_ylim(ye[0], ye[-1])
        px, py = res.preset_point
        if px is not None and py is not None and v in rmap.point:
            f = rmap.point[v][0]
            from matplotlib import colormaps

            ax.plot([px], [py], marker="*", ms=15, mfc=colormaps["RdYlGn"](float(f)),
                    mec="k", mew=1.3, ls="none")
        full = 100 * float(np.mean(frac >= 1.0))
        pt = f"; the preset: {100 * rmap.point[v][0]:.0f}%" if v in rmap.point else ""
        ax.set_title(f"{VARIANT_LABELS.get(v, v)}: stable on every sample in\n{full:.0f}% "
                     f"of the cells{pt}", fontsize=8, loc="left")
        ax.set_xlabel(f"{res.x.name} [{units['x']['unit']}]", fontsize=8)
        ax.set_ylabel(f"{res.y.name} [{units['y']['unit']}]", fontsize=8)
        ax.tick_params(labelsize=7)
    fig.subplots_adjust(left=0.08, right=0.86, bottom=0.12, top=0.84, wspace=0.3,
                        hspace=0.45)
    if mesh is not None:
        fig.colorbar(mesh, ax=axes, shrink=0.8,
                     label="fraction of samples stable")
    fig.suptitle(f"Robust map: {res.preset.name}, {len(rmap.samples)} samples of "
                 f"{', '.join(rmap.samples.names)} per cell (black: the 100 % border)",
                 fontsize=9)
    fig.savefig(str(path), dpi=dpi)



def main_robust_map(args, preset: Preset, x: Axis, y: Axis, variants, out: Path) -> int:
    """``psmc-tuner map --vary ...`` (called by :func:`app.map.cli.main` inside its
    bad-input handling: a ValueError here is one line and exit status 2)."""
    box = unc.make_box(preset, args.vary)
    samples = unc.make_samples(preset, box, args.samples, args.seed)
    rmap = compute_robust_map(preset, x, y, variants, args.duration, box, samples,
                              args.executor, args.scheduler, args.workers,
                              progress=not args.no_progress)
    res = rmap.result
    lines = [f"{preset.name}: robust map {x.name} × {y.name} ({x.count} × {y.count} cells × "
             f"{len(samples)} samples, {res.duration:g} s each) in {res.seconds:.1f} s on "
             f"{res.executor}"]
    for v in variants:
        full = 100 * float(np.mean(rmap.fraction[v] >= 1.0))
        pt = (f"; the preset {100 * rmap.point[v][0]:.0f}% ({rmap.point[v][1]} at worst)"
              if v in rmap.point else "")
        lines.append(f"  {v:10s} stable on every sample in {full:.0f}% of the cells{pt}")
    write_outputs(out, "map", rmap, plot_robust_map, "\n".join(lines))
    return 0
