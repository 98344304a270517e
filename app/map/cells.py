"""Cells of a map: build each cell's lane, run a chunk of them, measure and label them.

A chunk is a :class:`Chunk` (plain data: the preset as TOML text, the variant, the two
axis names and the cells' values), so that any executor can ship it to another process
or machine; :func:`run_chunk` returns plain lists. The result of a cell depends only on
its own values, never on the chunk it ran in.

**1-DOF cells** run in :mod:`app.run.batch1dof` (one compiled loop over the chunk's
lanes, each lane equal to ``run_1dof`` on the cell's preset to the bit); lanes the kernel
does not cover (an elastic joint) run through ``run_1dof`` itself. The metrics are Exp. I's
(:func:`app.experiments.exp1.lane_metrics`: ``rms_err`` for t >= 0.5 s, ``lost``, ...),
plus two that the labels use:

* ``lost_contact``: the fraction of samples from the first contact on at which contact is
  wanted (f_d < 0) but lost (f >= 0); 1 if contact is wanted and never made, NaN if it is
  never wanted. (Exp. I starts in contact, so there it equals ``lost``; Exp. II starts
  1 cm away, and the approach is not a bounce.)
* ``osc``: the RMS of f - f_d [N] over the *settled* samples: contact wanted, at least
  0.3 s after the first contact and after the last change of f_d. What is left there is
  the sustained oscillation (or offset), not the step response.

**Labels**, first rule that holds:

1. ``diverged``: the plant's state left its limits (non-finite, or beyond
   ``position_limit`` / ``speed_limit`` of :class:`~plants.joint1dof.Joint1DOFParams`):
   the run-away of :class:`~app.run.loop.DivergedError`;
2. ``bouncing``: ``lost_contact`` > 1 % (contact lost for more than 10 ms a second);
3. ``oscillating``: ``osc`` > 1 N (a fifth of Exp. I's 5 N step in f_d);
4. ``stable``: otherwise.

**Arm cells** (an arm preset, e.g. exp4) are one pinocchio closed-loop run each
(:func:`app.run.arm_lanes.run_arm`), measured as Exp. IV (:func:`app.experiments.exp4.
lane_metrics` after the hand's fade-in: ``path_rms``, ``f_peak``, ``f_rms``,
``f_roughness``, ``sat_j*``). Their labels: ``diverged`` if the state left its limits or
the tool lost the hand's circle (``path_rms`` > half its radius); ``oscillating`` if the
hand feels a rough force (``f_roughness`` > 30 N/s, five times PSMC2+AFF's at Table I);
else ``stable``. (Exp. IV has no environment, so no ``bouncing``.)
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from typing import Sequence

import numpy as np

from app.experiments.common import run_1dof
from app.experiments.exp1 import lane_metrics
from app.io.presets import build_lanes, hand_motion, parse_preset
from app.map.axes import GAIN_AXES, apply
from app.map.batch_metrics import metrics_rows
from app.map.rules import LABELS, RULES, T_RMS_FROM  # noqa: F401 - part of this module's API
from app.run import batch1dof
from app.run.batch_cells import pack_cells
from app.run.loop import DivergedError, Lane, Trace
from controllers import LABELS as SCHEME_LABELS
from controllers import Admittance, GainError, make_controller


@dataclasses.dataclass(frozen=True)
class Chunk:
    """A piece of work: ``cells`` = [(row, column, x value, y value), ...]."""

    preset_toml: str
    variant: str
    x_name: str
    y_name: str
    cells: tuple
    duration: float


def contact_metrics(t: np.ndarray, f: np.ndarray, f_d: np.ndarray,
                    settle: float = RULES["settle_s"]) -> tuple[float, float]:
    """``(lost_contact, osc)`` of one lane (1-D arrays; see the module docstring)."""
    want = f_d < 0.0
    if not np.any(want):
        return math.nan, math.nan
    touch = np.flatnonzero(f < 0.0)
    if touch.size == 0:
        return 1.0, math.nan
    k0 = touch[0]
    lost_contact = float(np.count_nonzero(want[k0:] & (f[k0:] >= 0.0))
                         / max(1, np.count_nonzero(want[k0:])))
    changes = np.r_[0, np.flatnonzero(np.diff(f_d) != 0.0) + 1]
    last_change = changes[np.searchsorted(changes, np.arange(t.size), side="right") - 1]
    settled = want & (t - t[last_change] >= settle - 1e-12) & (t - t[k0] >= settle - 1e-12)
    if not np.any(settled):
        return lost_contact, math.nan
    e = (f - f_d)[settled]
    return lost_contact, float(np.sqrt(np.mean(e * e)))


def label_1dof(m: dict) -> str:
    """The label of a 1-DOF cell from its metrics (rules in the module docstring)."""
    if m["diverged"]:
        return "diverged"
    if m["lost_contact"] > RULES["lost_contact"]:  # NaN (contact never wanted) is False
        return "bouncing"
    if m["osc"] > RULES["osc_N"]:
        return "oscillating"
    return "stable"


def label_arm(m: dict, radius: float) -> str:
    """The label of an arm cell (Exp. IV metrics; rules in the module docstring)."""
    if m["diverged"] or not m["path_rms"] <= RULES["arm_path_fraction_of_radius"] * radius:
        return "diverged"
    if m["f_roughness"] > RULES["arm_roughness_N_per_s"]:
        return "oscillating"
    return "stable"


def cell_preset(preset, x_name: str, y_name: str, xv: float, yv: float):
    """The preset of one cell: ``preset`` with the two axis values set."""
    return apply(preset, {x_name: xv, y_name: yv})


def run_chunk(chunk: Chunk) -> dict:
    """Run the chunk's cells; ``{"cells": [(row, col), ...], "labels": [...],
    "metrics": {key: [...]}}`` with one entry per cell, in the chunk's order."""
    preset = parse_preset(chunk.preset_toml, source="<map preset>")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        if preset.plant.get("kind") == "arm":
            rows = [_arm_cell(preset, chunk, c) for c in chunk.cells]
        else:
            rows = _cells_1dof(preset, chunk)
    keys = list(rows[0][1]) if rows else []
    return {
        "cells": [(c[0], c[1]) for c in chunk.cells],
        "labels": [label for label, _ in rows],
        "metrics": {k: [float(m[k]) for _, m in rows] for k in keys},
    }


def _cells_1dof(preset, chunk: Chunk) -> list[tuple[str, dict]]:

    schedule = preset.scenario.f_d_schedule()  # one schedule object: evaluated once
    names = {chunk.x_name, chunk.y_name}
    # What build_lanes(cell, [variant]) builds, made once per chunk where the axes leave it
    # alone: the batched kernel only reads a lane's objects, so equal ones may be shared.
    new_plant = bool(names & {"mass", "friction", "stiffness"})
    new_adm = bool(names & {"m", "b"})
    (base,) = build_lanes(preset, [chunk.variant])
    base_motion = hand_motion(preset, base.plant)
    if not new_plant and batch1dof.batch_reason(base) is None:
        rows = _cells_packed(preset, chunk, base, base_motion, schedule)
        if rows is not None:
            return rows
    lanes, motions = [], []
    for _, _, xv, yv in chunk.cells:
        cell = cell_preset(preset, chunk.x_name, chunk.y_name, xv, yv)
        if new_plant:
            (lane,) = build_lanes(cell, [chunk.variant])
            motion = hand_motion(cell, lane.plant)
        else:
            vo = cell.virtual_object
            adm = Admittance(vo.m, vo.b, cell.dt, 1) if new_adm else base.admittance
            servo = make_controller(chunk.variant, cell.gains, cell.dt, 1)
            lane = Lane(SCHEME_LABELS[chunk.variant], servo, adm, base.plant)
            motion = base_motion
        lane.f_d = schedule
        lanes.append(lane)
        motions.append(motion)
    fast = [batch1dof.batch_reason(lane) is None for lane in lanes]
    if not all(fast) and not new_plant:  # run_1dof advances the objects: one lane each
        lanes = []
        for _, _, xv, yv in chunk.cells:
            (lane,) = build_lanes(cell_preset(preset, chunk.x_name, chunk.y_name, xv, yv),
                                  [chunk.variant])
            lane.f_d = schedule
            lanes.append(lane)
        motions = [hand_motion(preset, lane.plant) for lane in lanes]
    return rows_1dof(lanes, motions, chunk.duration, preset.dt, fast)


def _cells_packed(preset, chunk: Chunk, base, motion, schedule) -> list | None:
    """The chunk's cells as rows of one :func:`app.run.batch_cells.pack_cells` batch (axes of
    gains and of m, b only), the metrics over the whole arrays
    (:mod:`app.map.batch_metrics`). None when a value is refused, so that the per-cell
    path names it as before."""

    cols = {chunk.x_name: [c[2] for c in chunk.cells], chunk.y_name: [c[3] for c in chunk.cells]}
    gains = {k: np.array(v, dtype=float) for k, v in cols.items() if k in GAIN_AXES}
    vo = {k: np.array(v, dtype=float) for k, v in cols.items() if k in ("m", "b")}
    if not chunk.cells or len(gains) + len(vo) != len(cols):
        return None
    dt = preset.dt
    n = int(round(chunk.duration / dt))
    f_d = [float(schedule(k * dt)) for k in range(n)]
    try:
        batch = pack_cells(base, chunk.variant, chunk.duration, dt, motion, f_d,
                                     gains, vo)
    except (GainError, ValueError):
        return None
    sig, end = batch1dof.run_batch(batch, ("f", "tau"), parallel=False)
    t = np.arange(n) * dt
    rows = metrics_rows(t, sig["f"], batch.fd[0], sig["tau"], batch.F, end, dt)
    return [(label_1dof(m), m) for m in rows]


def rows_1dof(lanes, motions, duration: float, dt: float,
              fast: Sequence[bool], f_d=None) -> list[tuple[str, dict]]:
    """Label and metrics of each 1-DOF lane (its scripted hand ``motions[i]``): one batched
    compiled loop over the lanes where ``fast[i]`` (:func:`app.run.batch1dof.batch_reason`
    is None), ``run_1dof`` for the others (same traces to the bit). ``f_d``: the batched
    lanes' common ``f_d(k dt)`` row when the caller has it (else ``pack`` evaluates it)."""

    traces: list = [None] * len(lanes)
    rows: list = [None] * len(lanes)
    idx = [i for i, ok in enumerate(fast) if ok]
    if idx:
        batch = batch1dof.pack([lanes[i] for i in idx], duration, dt,
                               [motions[i] for i in idx], f_d=f_d)
        sig, end = batch1dof.run_batch(batch, ("f", "tau"), parallel=False)
        n = batch.samples
        t = np.arange(n) * dt
        if batch.fd.shape[0] == 1:  # one f_d row for all: the metrics over the arrays at once

            for i, m in zip(idx, metrics_rows(t, sig["f"], batch.fd[0], sig["tau"], batch.F,
                                              end, dt)):
                rows[i] = (label_1dof(m), m)
            idx = []
        for j, i in enumerate(idx):
            tau = sig["tau"][j].reshape(n, 1)
            extra = {} if end[j] == n else {"diverged_at": int(end[j]) * dt}
            traces[i] = Trace(lanes[i].name, t, None, None, tau, sig["f"][j].reshape(n, 1),
                              batch.fd[batch.fd_row[j]].reshape(n, 1), None,
                              np.abs(tau) >= batch.F[j] * (1 - 1e-12), extra)
    for i, ok in enumerate(fast):
        if not ok:
            traces[i] = run_1dof([lanes[i]], duration, dt, hand_motion=motions[i],
                                 on_diverge="stop")[0]
    for i, tr in enumerate(traces):
        if rows[i] is None:
            m = lane_metrics(tr, T_RMS_FROM)
            m["lost_contact"], m["osc"] = contact_metrics(tr.t, tr.f[:, 0], tr.f_d[:, 0])
            rows[i] = (label_1dof(m), m)
    return rows


def _arm_cell(preset, chunk: Chunk, cell: Sequence) -> tuple[str, dict]:
    from app.experiments.exp4 import lane_metrics
    from app.run.arm_lanes import run_arm

    _, _, xv, yv = cell
    cp = cell_preset(preset, chunk.x_name, chunk.y_name, xv, yv)
    (lane,) = build_lanes(cp, [chunk.variant])
    motion = hand_motion(cp, lane.plant)
    radius = float(getattr(motion, "radius", cp.scenario.hand_amplitude))
    try:
        (tr,) = run_arm([lane], chunk.duration, cp.dt, hand_motion=motion)
    except DivergedError:
        m = {"path_rms": math.nan, "f_peak": math.nan, "f_rms": math.nan,
             "f_roughness": math.nan}
        m.update({f"sat_j{j + 1}": math.nan for j in range(lane.plant.dof)})
        m["diverged"] = 1.0
        return "diverged", m
    t0 = min(cp.scenario.hand_fade_in, 0.5 * chunk.duration)
    if motion is not None and hasattr(motion, "radius"):
        m = lane_metrics(tr, motion, t0)
    else:  # no circle to follow: the force metrics only
        fn = np.linalg.norm(tr.extra["f_sensor"][tr.t >= t0], axis=1)
        m = {"path_rms": 0.0, "f_peak": float(fn.max()), "f_rms": float(np.sqrt(np.mean(fn ** 2))),
             "f_roughness": float(np.sqrt(np.mean((np.diff(fn) / cp.dt) ** 2)))}
        radius = math.inf
    m["diverged"] = 0.0
    return label_arm(m, radius), m
