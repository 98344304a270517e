"""Robust maps (issue 14, part 5): map --vary colours each cell by the fraction of its
samples that are stable; the nominal sample's map is the plain map; a cell's fraction is
robust's on that cell's preset; an axis and a --vary naming one parameter is refused."""

from __future__ import annotations

import json

import numpy as np

from app.io.presets import load_preset
from app.map.axes import apply, parse_axis
from app.map.cli import main as map_main
from app.map.compute import compute_map
from app.robust import uncertainty as unc
from app.robust.compute import compute_robust
from app.robust.maps import compute_robust_map


def test_robust_map_cells_are_robust_runs_and_the_nominal_is_the_plain_map():
    p = load_preset("exp1-pole")
    x = parse_axis("K:1e4:2e5:3", True, p)
    y = parse_axis("m:1:8:3", True, p)
    box = unc.make_box(p, ["mass:6:10", "coulomb:5:15"])
    s = unc.make_samples(p, box, 6, seed=5)
    rmap = compute_robust_map(p, x, y, ["psmc2+aff"], 1.0, box, s, executor="serial")
    plain = compute_map(p, x, y, ["psmc2+aff"], 1.0, executor="serial")
    a, b = rmap.to_json(), plain.to_json()
    for key in ("labels", "metrics", "x", "y"):
        assert json.dumps(a[key]) == json.dumps(b[key])
    frac = rmap.fraction["psmc2+aff"]
    for iy, ix in ((0, 0), (2, 1), (1, 2)):
        cell = apply(p, {"K": x.values[ix], "m": y.values[iy]})
        r = compute_robust(cell, box, s, ["psmc2+aff"], 1.0, executor="serial")
        assert frac[iy, ix] == r.fraction("psmc2+aff")["stable"]
        assert a["robust"]["worst_label"][iy][ix] == r.labels["psmc2+aff"][r.worst("psmc2+aff")]
    assert len(set(np.ravel(frac).tolist())) >= 2  # a map with something to show
    point = compute_robust(p, box, s, ["psmc2+aff"], 1.0, executor="serial")
    assert a["preset_point"]["robust"]["psmc2+aff"]["fraction"] == \
        point.fraction("psmc2+aff")["stable"]


def test_cli_robust_map_and_bad_input(tmp_path, capsys):
    rc = map_main(["--preset", "exp1-rubber", "--x", "K:1e4:3e5:2", "--y", "L:1e4:3e5:2",
                   "--vary", "mass:6:10", "--samples", "3", "--duration", "0.6",
                   "--no-progress", "--out", str(tmp_path)])
    assert rc == 0
    data = json.loads((tmp_path / "map.json").read_text())
    assert data["robust"]["samples"] == 3 and len(data["robust"]["fraction"]) == 2
    assert (tmp_path / "map.png").stat().st_size > 10_000
    capsys.readouterr()
    for args, words in ((["--x", "mass:6:10:2", "--vary", "mass:6:10"], "same parameter"),
                        (["--vary", "mass:10:6"], "LO > HI"),
                        (["--vary", "mass:6:10", "--samples", "1"], "corners")):
        assert map_main([*args, "--out", str(tmp_path), "--no-progress"]) == 2
        err = capsys.readouterr().err.strip()
        assert words in err and len(err.splitlines()) == 1
