"""The map's executors: local processes and a Dask cluster give the same map; arm cells
run through them as one pinocchio closed-loop run each; a missing or unreachable Dask is
one line, exit status 2.

dask[distributed] is the optional extra ``[cluster]``; CI installs it, so these tests run
there (an import error here is a failure, not a skip).
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from run_util import json_without_run_details

from app.experiments.exp4 import lane_metrics
from app.io.presets import build_lanes, hand_motion, load_preset
from app.map import axes, cells, executors
from app.map.axes import parse_axis
from app.map.compute import compute_map
from app.run.arm_lanes import run_arm

ROOT = Path(__file__).resolve().parents[1]


def _small_map():
    preset = load_preset("exp1-pole")
    x = parse_axis("K:1e4:1e6:5", True, preset)
    y = parse_axis("L:1e4:1e6:4", True, preset)
    return preset, x, y


def test_local_and_a_two_worker_dask_cluster_give_identical_json():
    from distributed import LocalCluster

    preset, x, y = _small_map()
    local = compute_map(preset, x, y, ["psmc2+aff", "spid+aff"], 1.0, executor="local",
                        workers=2, chunk_size=6)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                      dashboard_address=None) as cluster:
        remote = compute_map(preset, x, y, ["psmc2+aff", "spid+aff"], 1.0, executor="dask",
                             scheduler=cluster.scheduler_address, chunk_size=5)
        assert len(cluster.workers) == 2
    a, b = local.to_json(), remote.to_json()
    assert a["executor"] == "local" and b["executor"] == "dask"
    assert json_without_run_details(a) == json_without_run_details(b)
    serial = compute_map(preset, x, y, ["psmc2+aff", "spid+aff"], 1.0, executor="serial")
    assert json_without_run_details(serial.to_json()) == json_without_run_details(a)
    labels = set(np.ravel(a["maps"]["spid+aff"]["labels"]))
    assert len(labels) >= 2  # a map with something to compare


def test_cli_dask_without_address_starts_a_local_cluster(tmp_path):
    out = subprocess.run(
        [sys.executable, "-m", "app", "map", "--preset", "exp1-rubber", "--x", "K:2e4:1e5:3",
         "--y", "L:2e4:1e5:2", "--duration", "0.6", "--executor", "dask", "--workers", "2",
         "--no-progress", "--out", str(tmp_path / "dask")],
        cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    data = json.loads((tmp_path / "dask" / "map.json").read_text())
    assert data["executor"] == "dask" and np.shape(data["labels"]) == (2, 3)
    preset = load_preset("exp1-rubber")
    local = compute_map(preset, parse_axis("K:2e4:1e5:3"), parse_axis("L:2e4:1e5:2"),
                        ["psmc2+aff"], 0.6, executor="serial").to_json()
    assert json_without_run_details(data) == json_without_run_details(local)


def test_unreachable_scheduler_is_one_line_exit_2(tmp_path, monkeypatch):
    out = subprocess.run(
        [sys.executable, "-c",
         "import app.map.executors as e; e.CONNECT_TIMEOUT_S = 2; from app.map.cli import main; "
         "raise SystemExit(main(['--x', 'K:1e4:2e4:2', '--y', 'L:1e4:2e4:2', '--executor', "
         f"'dask', '--scheduler', 'tcp://127.0.0.1:9', '--out', {str(tmp_path)!r}]))"],
        cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert out.returncode == 2
    assert "cannot reach the Dask scheduler 'tcp://127.0.0.1:9'" in out.stderr
    assert "Traceback" not in out.stderr and len(out.stderr.strip().splitlines()) == 1


def test_missing_dask_is_one_line(monkeypatch):
    import builtins

    real_import = builtins.__import__

    def no_distributed(name, *args, **kwargs):
        if name == "distributed" or name.startswith("distributed."):
            raise ImportError("no distributed here")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_distributed)
    with pytest.raises(executors.ExecutorError, match=r"pip install -e '\.\[cluster\]'"):
        executors.make_executor("dask")


def test_arm_cells_run_through_the_executor_as_one_pinocchio_run_each():
    preset = load_preset("exp4")
    x = parse_axis("K:0.5:2:2", preset=preset)
    y = parse_axis("b:1:3:2", preset=preset)
    res = compute_map(preset, x, y, ["psmc2+aff"], 2.0, executor="local", workers=2)
    data = res.to_json()
    assert np.shape(data["labels"]) == (2, 2) and data["x"]["unit"] == "× preset"
    point = data["preset_point"]
    assert (point["x"], point["y"]) == (1.0, 1.0)
    assert point["labels"] == {"psmc2+aff": "stable"}  # Table I's own point (Exp. IV)
    # one cell again, directly: the same pinocchio closed loop, the same Exp. IV metrics
    iy, ix = 1, 0
    cell = axes.apply(preset, {"K": x.values[ix], "b": y.values[iy]})
    (lane,) = build_lanes(cell, ["psmc2+aff"])
    motion = hand_motion(cell, lane.plant)
    (tr,) = run_arm([lane], 2.0, cell.dt, hand_motion=motion)
    m = lane_metrics(tr, motion, min(cell.scenario.hand_fade_in, 1.0))
    for key in ("path_rms", "f_peak", "f_rms", "f_roughness"):
        assert data["metrics"][key][iy][ix] == pytest.approx(m[key], rel=1e-12)
    m["diverged"] = 0.0
    assert data["labels"][iy][ix] == cells.label_arm(m, motion.radius)
    # PSMC2+AFF follows the circle at Table I's gains (Exp. IV): stable there
    assert data["labels"][0][1] != "diverged"
