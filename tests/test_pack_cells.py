"""The map's packed path: cells as rows of one batch (app.run.batch_cells.pack_cells) and their
metrics over whole arrays (app.map.batch_metrics), each cell equal to the bit to ``run_1dof``
on the cell's own preset measured one trace at a time (exp1.lane_metrics and
cells.contact_metrics), over a grid of cells, every variant, and each environment."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from app.experiments.common import run_1dof
from app.experiments.exp1 import lane_metrics
from app.io.presets import build_lanes, hand_motion, load_preset, parse_preset, preset_to_toml
from app.map import axes, cells
from app.map.batch_metrics import metrics_rows
from app.run import batch1dof, batch_cells
from app.run.loop import Trace
from controllers import VARIANTS

GRIDS = [  # (preset, x axis and values, y axis and values)
    ("exp1-rubber", "K", (1e4, 6e4, 3e5), "L", (1e4, 3e5)),  # rubber sheet
    ("exp1-pole", "m", (0.2, 5.0), "b", (0.5, 20.0)),  # wall, the virtual object's axes
    ("exp2", "H", (0.1, 0.6), "J", (0.0, 0.2)),  # starts in free space, then the wall
    ("exp3", "F", (8.0, 40.0), "B", (200.0, 3000.0)),  # exp3's environment
    ("exp1-pole", "M", (0.0, 30.0), "b", (0.3, 8.0)),  # a gain and the virtual object
]


def _same(a: float, b: float) -> bool:
    return (math.isnan(a) and math.isnan(b)) or a == b


def _reference(preset, x_name, xv, y_name, yv, variant, duration):
    cell = axes.apply(preset, {x_name: xv, y_name: yv})
    (lane,) = build_lanes(cell, [variant])
    (tr,) = run_1dof([lane], duration, cell.dt, hand_motion=hand_motion(cell, lane.plant),
                     on_diverge="stop")
    m = lane_metrics(tr, cells.T_RMS_FROM)
    m["lost_contact"], m["osc"] = cells.contact_metrics(tr.t, tr.f[:, 0], tr.f_d[:, 0])
    return cells.label_1dof(m), m


def _chunk(preset, x_name, xs, y_name, ys, variant, duration):
    grid = tuple((iy, ix, xv, yv) for iy, yv in enumerate(ys) for ix, xv in enumerate(xs))
    return cells.Chunk(preset_to_toml(preset), variant, x_name, y_name, grid, duration)


@pytest.mark.parametrize("variant", VARIANTS)
@pytest.mark.parametrize("grid", GRIDS, ids=[f"{g[0]}-{g[1]}x{g[3]}" for g in GRIDS])
def test_packed_cells_equal_run_1dof_to_the_bit(grid, variant, monkeypatch):
    name, x_name, xs, y_name, ys = grid
    preset = load_preset(name)
    duration = 1.0
    packed = []
    real = cells._cells_packed
    monkeypatch.setattr(cells, "_cells_packed",
                        lambda *a: packed.append(real(*a)) or packed[-1])
    res = cells.run_chunk(_chunk(preset, x_name, xs, y_name, ys, variant, duration))
    assert packed and packed[0] is not None  # the chunk went the packed way
    j = 0
    for yv in ys:
        for xv in xs:
            label, m = _reference(preset, x_name, xv, y_name, yv, variant, duration)
            assert res["labels"][j] == label
            assert list(res["metrics"]) == list(m)
            for key, want in m.items():
                have = res["metrics"][key][j]
                assert _same(have, float(want)), (xv, yv, key, have, want)
            j += 1


def test_diverged_and_saturating_cells_are_measured_as_one_trace_is():
    pole = load_preset("exp1-pole")
    preset = parse_preset(preset_to_toml(dataclasses.replace(
        pole, plant={**pole.plant, "speed_limit": 0.05})))
    xs, ys = (1e3, 1e5, 1e7), (12.0, 400.0, 4000.0)
    labels = set()
    for variant in ("spid", "psmc2+aff"):
        res = cells.run_chunk(_chunk(preset, "K", xs, "F", ys, variant, 1.0))
        labels |= {f"{variant}:{lab}" for lab in res["labels"]}
        j = 0
        for yv in ys:
            for xv in xs:
                label, m = _reference(preset, "K", xv, "F", yv, variant, 1.0)
                assert res["labels"][j] == label
                for key, want in m.items():
                    assert _same(res["metrics"][key][j], float(want)), (variant, xv, yv, key)
                j += 1
    assert "spid:diverged" in labels and len(labels) >= 3, labels


def test_pack_cells_rows_are_the_rows_pack_makes_of_each_cell():
    preset = load_preset("exp1-rubber")
    for variant in ("psmc2+aff", "spid+aff"):
        (base,) = build_lanes(preset, [variant])
        ks, ms = np.array([2e4, 9e4, 2e5]), np.array([0.5, 1.0, 3.0])
        batch = batch_cells.pack_cells(base, variant, 0.2, preset.dt,
                                     hand_motion(preset, base.plant), None,
                                     {"K": ks}, {"m": ms})
        lanes, motions = [], []
        for k, m in zip(ks, ms):
            cell = axes.apply(preset, {"K": k, "m": m})
            (lane,) = build_lanes(cell, [variant])
            lanes.append(lane)
            motions.append(hand_motion(cell, lane.plant))
        ref = batch1dof.pack(lanes, 0.2, preset.dt, motions)
        np.testing.assert_array_equal(batch.C, ref.C)
        np.testing.assert_array_equal(batch.S, ref.S)
        np.testing.assert_array_equal(batch.F, ref.F)
        np.testing.assert_array_equal(batch.fd[batch.fd_row], ref.fd[ref.fd_row])
        np.testing.assert_array_equal(batch.noise[batch.z_row], ref.noise[ref.z_row])


def test_pack_cells_refuses_rows_of_different_lengths():
    preset = load_preset("exp1-rubber")
    (base,) = build_lanes(preset, ["psmc2+aff"])
    with pytest.raises(ValueError, match="one \\(N,\\) row per parameter"):
        batch_cells.pack_cells(base, "psmc2+aff", 0.1, preset.dt, None, None,
                             {"K": [1e4, 2e4]}, {"m": [1.0]})


def test_array_metrics_equal_one_trace_metrics_on_made_up_signals():
    """Saturation runs of both signs with gaps around 50 samples (reversals, jumps), contact
    lost and regained, a NaN tail (a diverged row), a row never in contact."""
    rng = np.random.default_rng(7)
    N, n, dt = 12, 1500, 1e-3
    t = np.arange(n) * dt
    f_d = np.where((t // 0.4) % 2 == 0, -8.0, -3.0)
    f_d[:100] = 0.0
    F = rng.uniform(5.0, 15.0, N)
    tau = np.cumsum(rng.normal(0.0, 2.0, (N, n)), axis=1)
    tau = np.clip(tau, -F[:, None], F[:, None])
    f = f_d + rng.normal(0.0, 3.0, (N, n))
    f[3] = np.abs(f[3])  # never in contact
    k = 200  # rows 7, 8: +F, then -F after 49 ... 53 unsaturated samples (the 50 of the rule)
    for g in range(49, 54):
        tau[7, k], tau[7, k + 1:k + 1 + g], tau[7, k + 1 + g] = F[7], 0.0, -F[7]
        tau[8, k:k + 3], tau[8, k + 3:k + 3 + g], tau[8, k + 3 + g] = -F[8], 0.5, F[8]
        k += g + 60
    end = np.full(N, n)
    end[5] = 700
    f[5, 700:] = np.nan
    tau[5, 700:] = np.nan
    tau[5, 699] = F[5]  # saturated, then NaN: the jump of that transition is NaN
    rows = metrics_rows(t, f, f_d, tau, F, end, dt)
    for i in range(N):
        sat = np.abs(tau[i]) >= F[i] * (1 - 1e-12)
        extra = {"diverged_at": end[i] * dt} if end[i] < n else {}
        tr = Trace("x", t, None, None, tau[i].reshape(n, 1), f[i].reshape(n, 1),
                   f_d.reshape(n, 1), None, sat.reshape(n, 1), extra)
        m = lane_metrics(tr, cells.T_RMS_FROM)
        m["lost_contact"], m["osc"] = cells.contact_metrics(t, f[i], f_d)
        assert list(rows[i]) == list(m)
        for key, want in m.items():
            assert _same(rows[i][key], float(want)), (i, key, rows[i][key], want)
    assert sum(r["reversals"] for r in rows) > 0 and max(r["max_jump"] for r in rows) > 0
    assert math.isnan(rows[5]["max_jump"]) and rows[5]["diverged"] == 1.0


@pytest.mark.parametrize("variant", ["psmc2+aff", "spid", "psmc"])
@pytest.mark.parametrize("grid", [
    ("exp1-pole", "mass", (4.0, 16.0), "friction", (0.0, 20.0)),
    ("exp1-rubber", "stiffness", (0.5, 2.0), "K", (2e4, 2e5)),
    ("exp2", "mass", (6.0, 12.0), "m", (0.5, 5.0)),
], ids=["pole-mass-friction", "rubber-stiffness-K", "exp2-mass-m"])
def test_plant_axes_lanes_measured_over_arrays_equal_run_1dof(grid, variant):
    """Axes of the plant build a lane per cell (rows_1dof), one f_d row shared: the metrics
    over the arrays are those of each trace alone, to the bit."""
    name, x_name, xs, y_name, ys = grid
    preset = load_preset(name)
    res = cells.run_chunk(_chunk(preset, x_name, xs, y_name, ys, variant, 1.0))
    j = 0
    for yv in ys:
        for xv in xs:
            label, m = _reference(preset, x_name, xv, y_name, yv, variant, 1.0)
            assert res["labels"][j] == label
            assert list(res["metrics"]) == list(m)
            for key, want in m.items():
                assert _same(res["metrics"][key][j], float(want)), (xv, yv, key)
            j += 1
