"""Compute a map: cut the grid into chunks, run them through an executor, assemble.

:func:`compute_map` returns a :class:`MapResult`, whose :meth:`MapResult.to_json` is the
``map.json`` format::

    {"preset": ..., "variant": ..., "duration": ..., "seconds": <wall time>,
     "x": {"name": "K", "values": [...], "log": ..., "unit": ...}, "y": {...},
     "labels": [[...]]  (len(y) rows of len(x)),
     "metrics": {"rms_err": [[...]], "lost": [[...]], ...},
     "preset_point": {"x": ..., "y": ..., "labels": {variant: ...}, "metrics": {...}},
     "rules": {...}, "executor": ...}

``preset_point`` is where the preset itself sits on the axes; it is run as one more cell
(it rarely falls on the grid), so its label is exact.

With several variants (``--variant all``, or a list ``psmc2+aff,spid+aff``) ``"variant"``
is ``"all"`` (the six) or the comma-joined names, ``"variants"`` lists them and ``"maps"``
holds ``{variant: {"labels": ..., "metrics": ...}}`` instead of the top-level ``labels``
and ``metrics``. NaN (a diverged cell's error) is written as null.
"""

from __future__ import annotations

import dataclasses
import math
import time
from typing import Callable, Sequence

import numpy as np

from app.io.presets import Preset, preset_to_toml
from app.map import axes as axes_mod
from app.map.axes import Axis
from app.map.cells import LABELS, RULES, Chunk, run_chunk
from app.map.executors import Progress, executor_for
from controllers import VARIANTS

#: Cells per chunk for the 1-DOF kernel: big enough that a chunk's fixed cost (parsing the
#: preset, building lanes, f_d) is small, small enough that the progress bar moves; a grid
#: is cut in at least ``CHUNKS_1DOF`` chunks of CHUNK_1DOF to CHUNK_1DOF_MAX cells.
CHUNK_1DOF = 64
CHUNK_1DOF_MAX = 256
CHUNKS_1DOF = 8
DEFAULT_DURATION_1DOF = 2.0
DEFAULT_DURATION_ARM = 6.0


@dataclasses.dataclass
class MapResult:
    """Labels (str arrays ``(len(y), len(x))``) and metric arrays per variant."""

    preset: Preset
    x: Axis
    y: Axis
    variants: tuple[str, ...]
    duration: float
    labels: dict[str, np.ndarray]
    metrics: dict[str, dict[str, np.ndarray]]
    seconds: float = 0.0
    executor: str = "local"
    #: The preset's own point run as one more cell: label and metrics per variant.
    point_labels: dict[str, str] = dataclasses.field(default_factory=dict)
    point_metrics: dict[str, dict[str, float]] = dataclasses.field(default_factory=dict)

    @property
    def preset_point(self) -> tuple[float | None, float | None]:
        """Where the preset itself sits on the two axes."""
        return (axes_mod.preset_value(self.preset, self.x.name),
                axes_mod.preset_value(self.preset, self.y.name))

    @property
    def variant_name(self) -> str:
        """The variant, ``"all"`` for the six, or the names joined by commas."""
        if len(self.variants) == 1:
            return self.variants[0]
        return "all" if tuple(self.variants) == VARIANTS else ",".join(self.variants)

    def counts(self, variant: str) -> dict[str, int]:
        lab = self.labels[variant]
        return {name: int(np.count_nonzero(lab == name)) for name in LABELS}

    def to_json(self) -> dict:
        def grid(a):
            return [[_clean(v) for v in row] for row in np.asarray(a).tolist()]

        def one(v):
            return {"labels": [list(r) for r in self.labels[v].tolist()],
                    "metrics": {k: grid(a) for k, a in self.metrics[v].items()}}

        px, py = self.preset_point
        out = {
            "preset": self.preset.name,
            "variant": self.variant_name,
            "duration": self.duration,
            "seconds": round(self.seconds, 3),
            "x": self.x.to_json(axes_mod.unit(self.preset, self.x.name)),
            "y": self.y.to_json(axes_mod.unit(self.preset, self.y.name)),
        }
        if len(self.variants) == 1:
            out.update(one(self.variants[0]))
        else:
            out["variants"] = list(self.variants)
            out["maps"] = {v: one(v) for v in self.variants}
        out["preset_point"] = {"x": px, "y": py}
        if self.point_labels:
            out["preset_point"]["labels"] = dict(self.point_labels)
            out["preset_point"]["metrics"] = {
                v: {k: _clean(float(x)) for k, x in m.items()}
                for v, m in self.point_metrics.items()}
        out["rules"] = dict(RULES)
        out["executor"] = self.executor
        return out


def _clean(v):
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


def chunks_for(preset: Preset, x: Axis, y: Axis, variants: Sequence[str], duration: float,
               size: int | None = None) -> list[Chunk]:
    """The grid cut into chunks of ``size`` cells (1 per chunk on an arm)."""
    text = preset_to_toml(preset)
    if size is None:
        size = 1 if axes_mod.is_arm(preset) else min(
            CHUNK_1DOF_MAX, max(CHUNK_1DOF, -(-x.count * y.count // CHUNKS_1DOF)))
    cells = [(iy, ix, xv, yv) for iy, yv in enumerate(y.values) for ix, xv in enumerate(x.values)]
    px, py = axes_mod.preset_value(preset, x.name), axes_mod.preset_value(preset, y.name)
    point = [(-1, -1, px, py)] if px is not None and py is not None else []
    out = []
    for v in variants:
        for k in range(0, len(cells), size):
            part = cells[k:k + size]
            if k + size >= len(cells) and not axes_mod.is_arm(preset):
                part = part + point  # the preset's own point rides with the last chunk
            out.append(Chunk(text, v, x.name, y.name, tuple(part), float(duration)))
        if point and axes_mod.is_arm(preset):
            out.append(Chunk(text, v, x.name, y.name, tuple(point), float(duration)))
    return out


def compute_map(
    preset: Preset,
    x: Axis,
    y: Axis,
    variants: Sequence[str],
    duration: float | None = None,
    executor="local",
    scheduler: str | None = None,
    workers: int | None = None,
    progress: bool | Callable[[int, int], None] = False,
    chunk_size: int | None = None,
) -> MapResult:
    """Run every cell of the ``x`` × ``y`` grid for each variant.

    Args:
        preset: the scenario (a validated :class:`~app.io.presets.Preset`).
        x, y: the axes (:func:`app.map.axes.parse_axis`).
        variants: one or more of ``controllers.VARIANTS``.
        duration: simulated seconds per cell (default 2 s on the 1-DOF robot, 6 s on an arm).
        executor: ``"local"``, ``"dask"``, ``"serial"``, or an executor object (kept open).
        scheduler: Dask scheduler address (``--executor dask``); None starts a LocalCluster.
        progress: True for a tqdm bar, or ``progress(done_cells, total_cells)``.
    """
    if duration is None:
        duration = DEFAULT_DURATION_ARM if axes_mod.is_arm(preset) else DEFAULT_DURATION_1DOF
    t0 = time.perf_counter()
    tasks = chunks_for(preset, x, y, variants, duration, chunk_size)
    total = sum(len(c.cells) for c in tasks)
    point_labels: dict[str, str] = {}
    point_metrics: dict[str, dict[str, float]] = {}
    labels = {v: np.full((y.count, x.count), "", dtype=object) for v in variants}
    metrics: dict[str, dict[str, np.ndarray]] = {v: {} for v in variants}
    with executor_for(executor, scheduler, workers) as ex, \
            Progress(progress, total, desc=f"map {x.name}×{y.name}", unit="cell",
                     mininterval=0.2) as prog:
        for i, res in ex.run(run_chunk, tasks):
            v = tasks[i].variant
            for j, (iy, ix) in enumerate(res["cells"]):
                if iy < 0:  # the preset's point
                    point_labels[v] = res["labels"][j]
                    point_metrics[v] = {k: vals[j] for k, vals in res["metrics"].items()}
                    continue
                labels[v][iy, ix] = res["labels"][j]
                for key, vals in res["metrics"].items():
                    arr = metrics[v].get(key)
                    if arr is None:  # not setdefault: that would make a grid per cell and key
                        arr = metrics[v][key] = np.full((y.count, x.count), math.nan)
                    arr[iy, ix] = vals[j]
            prog.add(len(res["cells"]))
    labels = {v: a.astype(str) for v, a in labels.items()}
    return MapResult(preset, x, y, tuple(variants), float(duration), labels, metrics,
                     time.perf_counter() - t0, getattr(ex, "name", type(ex).__name__),
                     {v: point_labels[v] for v in variants if v in point_labels},
                     {v: point_metrics[v] for v in variants if v in point_metrics})
