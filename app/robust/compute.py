"""Robustness of one gain set: the preset's scenario run on every sample of the box.

:func:`compute_robust` cuts the samples into chunks (:class:`RobustChunk`, plain data, so
any executor of :mod:`app.map.executors` can ship them), runs them and assembles a
:class:`RobustResult`, whose :meth:`RobustResult.to_json` is ``robust.json``::

    {"preset", "variants", "duration", "seconds" (wall), "executor",
     "method" (lhs | grid), "seed", "samples" (N),
     "box": {name: {"lo", "hi", "nominal", "unit"}},
     "values": {name: [N values]}, "kinds": [nominal | corner | lhs | grid, ...],
     "influence": {name: |Spearman ρ| of the value against the label's severity},
     "results": {variant: {"fraction": {label: share of the samples},
                           "labels": [N], "metrics": {key: [N]},
                           "nominal": {"label", "metrics"},
                           "worst": {"index", "values", "label", "metrics"}}},
     "rules": the map's label thresholds}

**Each sample** is the preset with the sample's values set (:func:`app.robust.uncertainty.
apply`), run and labelled exactly as a map cell (:mod:`app.map.cells`): on the 1-DOF robot
one compiled loop over the chunk's samples (:mod:`app.run.batch1dof`, each lane equal to
``run_1dof`` on that sample's preset to the bit), Exp. I's metrics plus ``lost_contact``
and ``osc``, labels by :func:`app.map.cells.label_1dof`; on an arm one
:func:`app.run.arm_lanes.run_arm` per sample, Exp. IV's metrics after the hand's fade-in,
labels by :func:`app.map.cells.label_arm` (a run that diverges is the label ``diverged``,
its metrics NaN, never an error).

**The worst sample** is the one with the most severe label (diverged > bouncing >
oscillating > stable), and among those the largest ``rms_err`` (1-DOF) or ``path_rms``
(arm); NaN counts as the largest.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time
import warnings
from typing import Callable, Sequence

import numpy as np

from app.io.presets import Preset, build_lanes, hand_motion, parse_preset, preset_to_toml
from app.map.cells import LABELS, RULES, label_arm, rows_1dof
from app.map.executors import Progress, executor_for
from app.robust import uncertainty as unc
from app.robust.linear import linear_samples
from app.run import batch1dof
from app.run.loop import DivergedError

CHUNK_1DOF = 64
SEVERITY = {"stable": 0, "oscillating": 1, "bouncing": 2, "diverged": 3}
#: Serial in this process below this many 1-DOF lane-seconds (a worker pool costs more).
SERIAL_LANE_SECONDS = 2000.0


@dataclasses.dataclass(frozen=True)
class RobustChunk:
    """Samples of one variant: ``rows`` = ((index, (value, ...)), ...) over ``names``."""

    preset_toml: str
    variant: str
    names: tuple
    rows: tuple
    duration: float
    #: Gains and virtual object set on every sample: ((name, value or per-joint tuple), ...)
    #: with names of ``controllers.GAIN_FIELDS`` and m, b (the tuner's trials).
    overrides: tuple = ()


@functools.lru_cache(maxsize=8192)
def sample_preset(preset_toml: str, names: tuple, values: tuple) -> Preset:
    """One sample's preset (parsed and validated once per process: the tuner's trials
    reuse the samples with other gains)."""
    preset = parse_preset(preset_toml, source="<robust preset>")
    return unc.apply(preset, dict(zip(names, values)))


def with_overrides(preset: Preset, overrides) -> Preset:
    """``preset`` with gains / virtual object values set (validated by their classes)."""
    if not overrides:
        return preset
    ov = {k: (np.asarray(v, float) if isinstance(v, tuple) else float(v)) for k, v in overrides}
    gains = {k: v for k, v in ov.items() if k not in ("m", "b")}
    vo = {k: v for k, v in ov.items() if k in ("m", "b")}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return dataclasses.replace(
            preset, gains=preset.gains.replace(**gains) if gains else preset.gains,
            virtual_object=dataclasses.replace(preset.virtual_object, **vo) if vo
            else preset.virtual_object)


def run_samples(chunk: RobustChunk) -> dict:
    """Run a chunk; ``{"index": [...], "labels": [...], "metrics": {key: [...]}}``."""
    preset = parse_preset(chunk.preset_toml, source="<robust preset>")
    presets = [with_overrides(sample_preset(chunk.preset_toml, chunk.names, values),
                              chunk.overrides) for _, values in chunk.rows]
    rows = run_presets(presets, chunk.variant, chunk.duration, preset.plant.get("kind") == "arm")
    keys = list(rows[0][1]) if rows else []
    return {"index": [i for i, _ in chunk.rows], "labels": [lab for lab, _ in rows],
            "metrics": {k: [float(m[k]) for _, m in rows] for k in keys}}


def run_presets(presets: Sequence[Preset], variant: str, duration: float,
                arm: bool) -> list[tuple[str, dict]]:
    """Label and metrics of each preset (warnings silenced): one arm run each
    (:func:`run_arm_sample`), or the 1-DOF ones together (:func:`run_1dof_samples`)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        if arm:
            return [run_arm_sample(p, variant, duration) for p in presets]
        return run_1dof_samples(presets, variant, duration)


def run_1dof_samples(presets: Sequence[Preset], variant: str,
                     duration: float) -> list[tuple[str, dict]]:
    """Label and metrics of each 1-DOF preset: one batched compiled loop where it applies,
    ``run_1dof`` otherwise (same traces to the bit)."""
    lanes, motions = [], []
    for p in presets:
        (lane,) = build_lanes(p, [variant])
        lanes.append(lane)
        motions.append(hand_motion(p, lane.plant))
    fast = [batch1dof.batch_reason(lane) is None for lane in lanes]
    idx = [i for i, ok in enumerate(fast) if ok]
    keys = {_fd_key(presets[i]) for i in idx}
    f_d = (_fd_row(keys.pop(), lanes[idx[0]].f_d, duration, presets[0].dt)
           if len(keys) == 1 else None)  # one schedule for the whole box: evaluated once
    return rows_1dof(lanes, motions, duration, presets[0].dt, fast, f_d=f_d)


def _fd_key(preset: Preset) -> tuple:
    sc = preset.scenario
    return (sc.f_d, tuple(sc.f_d_switch), sc.f_d_period)


_FD_ROWS: dict = {}


def _fd_row(key: tuple, f_d, duration: float, dt: float) -> np.ndarray:
    """``f_d(k dt)`` for the run, as :func:`app.run.batch1dof.pack` evaluates it, once per
    schedule (every sample of a box shares the scenario's; the tuner's trials reuse it)."""
    n = int(round(duration / dt))
    ck = (key, n, dt)
    if ck not in _FD_ROWS:
        if len(_FD_ROWS) > 32:
            _FD_ROWS.clear()
        _FD_ROWS[ck] = np.array([float(f_d(k * dt)) for k in range(n)])
    return _FD_ROWS[ck]


def run_arm_sample(preset: Preset, variant: str, duration: float) -> tuple[str, dict]:
    """Label and Exp. IV metrics of one arm run of ``preset`` (a map cell's rules)."""
    from app.experiments.exp4 import lane_metrics
    from app.run.arm_lanes import run_arm

    (lane,) = build_lanes(preset, [variant])
    motion = hand_motion(preset, lane.plant)
    circle = motion is not None and hasattr(motion, "radius")
    try:
        (tr,) = run_arm([lane], duration, preset.dt, hand_motion=motion)
    except DivergedError:
        m = {k: math.nan for k in ("path_rms", "f_peak", "f_rms", "f_roughness")}
        m.update({f"sat_j{j + 1}": math.nan for j in range(lane.plant.dof)})
        m["diverged"] = 1.0
        return "diverged", m
    t0 = min(preset.scenario.hand_fade_in, 0.5 * duration)
    if circle:
        m = lane_metrics(tr, motion, t0)
        radius = float(motion.radius)
    else:  # no circle to follow: the force metrics only
        fn = np.linalg.norm(tr.extra["f_sensor"][tr.t >= t0], axis=1)
        m = {"path_rms": 0.0, "f_peak": float(fn.max()),
             "f_rms": float(np.sqrt(np.mean(fn ** 2))),
             "f_roughness": float(np.sqrt(np.mean((np.diff(fn) / preset.dt) ** 2)))}
        radius = math.inf
    m["diverged"] = 0.0
    return label_arm(m, radius), m


@dataclasses.dataclass
class RobustResult:
    preset: Preset
    box: dict
    samples: unc.Samples
    variants: tuple
    duration: float
    labels: dict  # variant -> [N] str
    metrics: dict  # variant -> {key: np.ndarray (N,)}
    seconds: float = 0.0
    executor: str = "serial"
    #: The linear view (:mod:`app.robust.linear`): variant -> {key: (N,)}, or None.
    linear: dict | None = None

    def sample_presets(self) -> list[Preset]:
        text = preset_to_toml(self.preset)
        return [sample_preset(text, self.samples.names, tuple(float(x) for x in row))
                for row in self.samples.values]

    def linear_fraction(self, variant: str) -> float:
        """Share of the samples whose linear loops are all closed-loop stable."""
        lin = self.linear[variant]
        ok = [all(lin[k][i] == 1.0 for k in ("servo_stable", "contact_stable")
                  if math.isfinite(lin[k][i])) for i in range(len(self.samples))]
        return sum(ok) / len(ok)

    @property
    def arm(self) -> bool:
        return self.preset.plant.get("kind") == "arm"

    def fraction(self, variant: str) -> dict[str, float]:
        lab = self.labels[variant]
        return {k: sum(1 for x in lab if x == k) / len(lab) for k in LABELS}

    def worst(self, variant: str) -> int:
        score = self.metrics[variant]["path_rms" if self.arm else "rms_err"]
        keys = [(SEVERITY[lab], math.inf if not math.isfinite(s) else s, -i)
                for i, (lab, s) in enumerate(zip(self.labels[variant], score))]
        return max(range(len(keys)), key=keys.__getitem__)

    def influence(self) -> dict[str, float]:
        """|Spearman ρ| of each parameter against the label's severity, mean over variants."""
        from scipy.stats import spearmanr

        out = {}
        for j, name in enumerate(self.samples.names):
            x = self.samples.values[:, j]
            rhos = []
            for v in self.variants:
                sev = np.array([SEVERITY[lab] for lab in self.labels[v]], float)
                if np.ptp(x) == 0 or np.ptp(sev) == 0:
                    rhos.append(0.0)
                    continue
                rho = float(spearmanr(x, sev).statistic)
                rhos.append(abs(rho) if math.isfinite(rho) else 0.0)
            out[name] = float(np.mean(rhos))
        return out

    def one(self, variant: str, i: int) -> dict:
        return {"label": self.labels[variant][i],
                "metrics": {k: _clean(float(a[i])) for k, a in self.metrics[variant].items()}}

    def to_json(self) -> dict:
        s = self.samples
        results = {}
        for v in self.variants:
            w = self.worst(v)
            results[v] = {
                "fraction": self.fraction(v),
                "labels": list(self.labels[v]),
                "metrics": {k: [_clean(float(x)) for x in a]
                            for k, a in self.metrics[v].items()},
                "nominal": self.one(v, 0),
                "worst": {"index": w, "values": s.sample(w), **self.one(v, w)},
            }
            if self.linear is not None:
                lin = self.linear[v]
                results[v]["linear"] = {
                    "fraction_stable": self.linear_fraction(v),
                    "nominal": {k: _clean(float(a[0])) for k, a in lin.items()},
                    "metrics": {k: [_clean(float(x)) for x in a] for k, a in lin.items()},
                }
        return {
            "preset": self.preset.name,
            "variants": list(self.variants),
            "duration": self.duration,
            "seconds": round(self.seconds, 3),
            "executor": self.executor,
            "method": s.method,
            "seed": s.seed,
            "samples": len(s),
            "box": {k: {"lo": lo, "hi": hi, "nominal": unc.nominal(self.preset, k),
                        "unit": unc.unit(self.preset, k)} for k, (lo, hi) in self.box.items()},
            "values": {k: [float(x) for x in s.values[:, j]] for j, k in enumerate(s.names)},
            "kinds": list(s.kinds),
            "influence": self.influence(),
            "results": results,
            "rules": dict(RULES),
        }


def _clean(v: float):
    return v if math.isfinite(v) else None


def chunks_for(preset: Preset, samples: unc.Samples, variants: Sequence[str],
               duration: float, size: int | None = None,
               overrides: tuple = ()) -> list[RobustChunk]:
    text = preset_to_toml(preset)
    arm = preset.plant.get("kind") == "arm"
    size = size or (1 if arm else CHUNK_1DOF)
    rows = [(i, tuple(float(x) for x in samples.values[i])) for i in range(len(samples))]
    return [RobustChunk(text, v, samples.names, tuple(rows[k:k + size]), float(duration),
                        tuple(overrides))
            for v in variants for k in range(0, len(rows), size)]


def default_executor(preset: Preset, samples: int, variants: int, duration: float) -> str:
    """``serial`` for a small 1-DOF job (a worker pool starts slower), else ``local``."""
    if preset.plant.get("kind") != "arm" and samples * variants * duration <= SERIAL_LANE_SECONDS:
        return "serial"
    return "local"


def compute_robust(preset: Preset, box: dict, samples: unc.Samples, variants: Sequence[str],
                   duration: float | None = None, executor="auto",
                   scheduler: str | None = None, workers: int | None = None,
                   progress: bool | Callable[[int, int], None] = False,
                   chunk_size: int | None = None, overrides: tuple = (),
                   linear: bool = False) -> RobustResult:
    """Run every sample for each variant (``executor``: auto | serial | local | dask, or an
    executor object, kept open)."""
    duration = float(duration or preset.scenario.duration)
    t0 = time.perf_counter()
    tasks = chunks_for(preset, samples, variants, duration, chunk_size, overrides)
    total = sum(len(c.rows) for c in tasks)
    if executor == "auto":
        executor = default_executor(preset, len(samples), len(variants), duration)
    n = len(samples)
    labels = {v: [""] * n for v in variants}
    metrics: dict = {v: {} for v in variants}
    with executor_for(executor, scheduler, workers) as ex, \
            Progress(progress, total, desc="robust", unit="run", mininterval=0.2) as prog:
        for i, res in ex.run(run_samples, tasks):
            v = tasks[i].variant
            for j, k in enumerate(res["index"]):
                labels[v][k] = res["labels"][j]
                for key, vals in res["metrics"].items():
                    metrics[v].setdefault(key, np.full(n, math.nan))[k] = vals[j]
            prog.add(len(res["index"]))
    result = RobustResult(preset, dict(box), samples, tuple(variants), duration, labels,
                          metrics, 0.0, getattr(ex, "name", "custom"))
    if linear:
        presets = [with_overrides(p, overrides) for p in result.sample_presets()]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            result.linear = linear_samples(presets, variants)
    result.seconds = time.perf_counter() - t0
    return result
