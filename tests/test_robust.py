"""Robustness (issue 14, parts 1-2): the ``[uncertainty]`` table, ``--vary``, the samples,
a sample applied to a preset, ``psmc-tuner robust``: each sample's metrics equal a single
run of that plant through the experiment's own runner, the Dask executor gives the same
robust.json as the local one, bad input is one line and exit status 2."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from run_util import json_without_run_details

from app.experiments import exp4
from app.experiments.common import run_1dof
from app.experiments.exp1 import lane_metrics
from app.io.base_joint import to_1dof_preset
from app.io.presets import (
    PresetError,
    build_lanes,
    for_robot,
    hand_motion,
    load_preset,
    parse_preset,
    preset_to_toml,
)
from app.map import cells
from app.robust import cli as robust_cli
from app.robust import uncertainty as unc
from app.robust.compute import compute_robust
from plants.arm import ArmParams
from plants.contact import RubberSheet


def _with_table(name: str, table: str):
    return parse_preset(preset_to_toml(load_preset(name)) + "\n[uncertainty]\n" + table)


# -- the table ----------------------------------------------------------------------------
def test_uncertainty_table_loads_and_round_trips():
    p = _with_table("exp1-rubber", "mass = [6, 10]\nrubber_factor = [0.5, 2.0]\n")
    assert p.uncertainty == {"mass": (6.0, 10.0), "rubber_factor": (0.5, 2.0)}
    assert parse_preset(preset_to_toml(p)) == p
    arm = _with_table("exp4", "coulomb = [0.5, 1.5]\nhand_period = [0.9, 1.1]\n")
    assert arm.uncertainty["hand_period"] == (0.9, 1.1)
    # presets without the table are unchanged (no empty table written)
    assert "uncertainty" not in preset_to_toml(load_preset("exp1-pole"))


@pytest.mark.parametrize("preset, entry, words", [
    ("exp1-rubber", "mass = [10, 6]", "LO > HI"),
    ("exp1-rubber", "mas = [1, 2]", "did you mean 'mass'"),
    ("exp1-rubber", "stiffness = [1e5, 2e5]", "does not apply"),  # rubber, not a wall
    ("exp1-pole", "rubber_factor = [0.5, 2]", "does not apply"),
    ("exp1-pole", "hand_period = [0.9, 1.1]", "does not apply"),  # nothing scripted
    ("exp4", "mass = [6, 10]", "does not apply"),  # an arm takes scales, no mass
    ("exp1-pole", "mass = [0, 10]", "out of range"),
    ("exp1-pole", "delay = [0, 1.5]", "whole samples"),
    ("exp1-pole", "mass = 10", "[lo, hi]"),
    ("exp1-pole", "mass = [1, inf]", "finite"),
])
def test_bad_uncertainty_entries_are_one_line(preset, entry, words):
    with pytest.raises(PresetError) as exc:
        _with_table(preset, entry + "\n")
    assert words in str(exc.value) and "\n" not in str(exc.value)


# -- samples ----------------------------------------------------------------------------
def test_samples_nominal_corners_and_a_latin_hypercube():
    p = load_preset("exp1-pole")
    box = unc.make_box(p, ["mass:6:10", "coulomb:5:15"])
    s = unc.make_samples(p, box, 24, seed=3)
    assert s.kinds[:5] == ("nominal", "corner", "corner", "corner", "corner")
    assert s.values[0].tolist() == [10.0, 10.0]  # the preset's own plant
    assert {tuple(v) for v in s.values[1:5]} == {(6, 5), (10, 5), (6, 15), (10, 15)}
    lhs = s.values[5:]
    assert len(lhs) == 19
    lo, hi = np.array([6.0, 5.0]), np.array([10.0, 15.0])
    u = (lhs - lo) / (hi - lo)
    for j in range(2):  # a Latin hypercube: one sample in each of the 19 strata per axis
        assert sorted(np.floor(u[:, j] * 19).astype(int).tolist()) == list(range(19))
    again = unc.make_samples(p, box, 24, seed=3)
    assert np.array_equal(again.values, s.values)
    other = unc.make_samples(p, box, 24, seed=4)
    assert not np.array_equal(other.values[5:], s.values[5:])


def test_grid_samples():
    p = load_preset("exp1-pole")
    box = unc.make_box(p, ["mass:6:10", "coulomb:5:15"])
    s = unc.make_samples(p, box, 9, grid=True)
    assert len(s) == 10 and s.kinds[0] == "nominal"
    assert sorted(set(s.values[1:, 0].tolist())) == [6.0, 8.0, 10.0]
    assert sorted(set(s.values[1:, 1].tolist())) == [5.0, 10.0, 15.0]


def test_too_few_samples_for_the_corners():
    p = load_preset("exp1-pole")
    box = unc.make_box(p, ["mass:6:10", "coulomb:5:15"])
    with pytest.raises(unc.UncertaintyError, match="corners"):
        unc.make_samples(p, box, 4)


def test_apply_sets_what_the_table_names():
    p = load_preset("exp1-pole")
    q = unc.apply(p, {"mass": 7.5, "coulomb": 3.0, "viscous": 9.0, "stiffness": 1e5,
                      "noise_std": 0.2})
    assert (q.plant["mass"], q.plant["coulomb"], q.plant["viscous"]) == (7.5, 3.0, 9.0)
    assert q.environment["stiffness"] == 1e5 and q.sensor["noise_std"] == 0.2
    r = unc.apply(load_preset("exp1-rubber"), {"rubber_factor": 2.0})

    assert r.environment["c1"] == 2.0 * RubberSheet.c1
    assert r.environment["c3"] == 2.0 * RubberSheet.c3
    arm = load_preset("exp4")
    a = unc.apply(arm, {"coulomb": 0.5, "viscous": 2.0, "hand_period": 1.1,
                        "hand_amplitude": 0.5})
    assert a.plant["coulomb"] == [0.5 * c for c in arm.plant["coulomb"]]
    assert a.plant["viscous"] == [2.0 * c for c in arm.plant["viscous"]]
    assert a.scenario.hand_frequency == arm.scenario.hand_frequency / 1.1
    assert a.scenario.hand_amplitude == 0.05


# -- each sample is a single run of that plant --------------------------------------------
def test_1dof_samples_equal_single_runs_of_run_1dof_to_the_bit():
    p = load_preset("exp1-rubber")
    box = unc.make_box(p, ["mass:6:10", "coulomb:5:15", "rubber_factor:0.5:2"])
    s = unc.make_samples(p, box, 11, seed=1)
    res = compute_robust(p, box, s, ["psmc2+aff", "psmc+aff"], duration=1.2, executor="serial")

    for v in ("psmc2+aff", "psmc+aff"):
        for i in (0, 3, 10):
            mass, coulomb, factor = s.values[i]
            env = dict(p.environment, c1=RubberSheet.c1 * factor, c3=RubberSheet.c3 * factor)
            q = parse_preset(preset_to_toml(dataclasses.replace(
                p, plant=dict(p.plant, mass=mass, coulomb=coulomb), environment=env)))
            (lane,) = build_lanes(q, [v])
            (tr,) = run_1dof([lane], 1.2, q.dt, hand_motion=hand_motion(q, lane.plant),
                             on_diverge="stop")
            m = lane_metrics(tr, cells.T_RMS_FROM)
            m["lost_contact"], m["osc"] = cells.contact_metrics(tr.t, tr.f[:, 0], tr.f_d[:, 0])
            got = {k: a[i] for k, a in res.metrics[v].items()}
            assert set(got) == set(m)
            for k in m:
                assert np.array_equal(got[k], m[k], equal_nan=True), (v, i, k)
            assert res.labels[v][i] == cells.label_1dof(m)
    # the two schemes differ on this box (psmc+aff bounces on rubber): a report with content
    assert res.fraction("psmc2+aff")["stable"] > res.fraction("psmc+aff")["stable"]


def test_exp4_samples_equal_the_experiment_runner_to_the_bit():
    p = load_preset("exp4")
    box = unc.make_box(p, ["coulomb:0.5:1.5"])
    s = unc.make_samples(p, box, 3)
    duration = 2.5
    res = compute_robust(p, box, s, ["psmc+aff"], duration=duration, executor="serial")
    plant = {k: v for k, v in p.plant.items() if k != "kind"}
    for i in range(3):
        scale = s.values[i, 0]
        params = ArmParams(**dict(plant, coulomb=[c * scale for c in p.plant["coulomb"]]))
        setup = exp4.exp4_setup(arm_params=params, period=1.0 / p.scenario.hand_frequency)
        ref = exp4.run(duration, setup=setup, variants=["psmc+aff"], progress=False)
        (m,) = ref.metrics["circle"].values()
        for k, x in m.items():
            assert res.metrics["psmc+aff"][k][i] == x, (i, k)
        assert res.labels["psmc+aff"][i] == cells.label_arm(dict(m, diverged=0.0), 0.1)


# -- executors ---------------------------------------------------------------------------
def test_dask_local_cluster_gives_the_same_robust_json_as_local():
    from distributed import LocalCluster

    p = load_preset("exp1-pole")
    box = unc.make_box(p, ["mass:6:10", "stiffness:1e5:4e5"])
    s = unc.make_samples(p, box, 12, seed=2)
    variants = ["psmc2+aff", "spid"]
    local = compute_robust(p, box, s, variants, 1.0, executor="local", workers=2,
                           chunk_size=5)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                      dashboard_address=None) as cluster:
        remote = compute_robust(p, box, s, variants, 1.0, executor="dask",
                                scheduler=cluster.scheduler_address, chunk_size=4)
    serial = compute_robust(p, box, s, variants, 1.0, executor="serial")
    a, b, c = local.to_json(), remote.to_json(), serial.to_json()
    assert (a["executor"], b["executor"], c["executor"]) == ("local", "dask", "serial")
    assert json_without_run_details(a) == json_without_run_details(b) == json_without_run_details(c)
    assert len(set(a["results"]["spid"]["labels"]) | set(a["results"]["psmc2+aff"]["labels"])) >= 2


# -- the command -------------------------------------------------------------------------
def test_cli_writes_robust_json_and_png(tmp_path, capsys):
    rc = robust_cli.main(["--preset", "exp1-rubber", "--vary", "mass:6:10", "--samples", "6",
                          "--variant", "psmc2+aff,psmc+aff", "--duration", "1.0",
                          "--no-progress", "--out", str(tmp_path)])
    assert rc == 0
    out = capsys.readouterr().out
    assert "psmc2+aff" in out and "worst" in out
    data = json.loads((tmp_path / "robust.json").read_text())
    assert data["samples"] == 6 and data["kinds"][:3] == ["nominal", "corner", "corner"]
    assert data["box"]["mass"] == {"lo": 6.0, "hi": 10.0, "nominal": 10.0, "unit": "kg"}
    for v in ("psmc2+aff", "psmc+aff"):
        r = data["results"][v]
        assert abs(sum(r["fraction"].values()) - 1.0) < 1e-12
        assert r["nominal"]["label"] == r["labels"][0]
        assert r["worst"]["values"]["mass"] == data["values"]["mass"][r["worst"]["index"]]
    assert (tmp_path / "robust.png").stat().st_size > 10_000


@pytest.mark.parametrize("args, words", [
    (["--vary", "mass:10:6"], "LO > HI"),
    (["--vary", "foo:1:2"], "unknown uncertainty name"),
    (["--vary", "stiffness:1:2"], "does not apply"),
    (["--vary", "mass:6"], "NAME:LO:HI"),
    (["--vary", "mass:a:b"], "numbers"),
    (["--vary", "mass:6:10", "--samples", "0"], "--samples 0"),
    (["--vary", "mass:6:10", "--samples", "2"], "corners"),
    (["--preset", "exp4", "--vary", "payload:-1:2"], "out of range"),
    (["--vary", "delay:0:2.5"], "whole samples"),
    (["--preset", "nope", "--vary", "mass:6:10"], "no preset named"),
    (["--vary", "mass:6:10", "--variant", "pid"], "is not one of"),
    ([], "nothing varies"),
])
def test_cli_bad_input_is_one_line_and_exit_2(args, words, capsys, tmp_path):
    assert robust_cli.main([*args, "--out", str(tmp_path), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert words in err and len(err.splitlines()) == 1


def test_the_table_follows_the_base_joint_translation():
    one = _with_table("exp1-rubber", "mass = [6, 10]\ncoulomb = [5, 15]\nviscous = [2.5, 20]\n")
    arm = for_robot(one, "ur5")  # loads in the app: mass has no arm name and is left out
    assert arm.uncertainty == {"coulomb": (0.5, 1.5), "viscous": (0.5, 4.0)}
    back = to_1dof_preset(arm)
    assert back.uncertainty["coulomb"] == pytest.approx((5.0, 15.0))
    assert back.uncertainty["viscous"] == pytest.approx((2.5, 20.0))
    e4 = to_1dof_preset(_with_table("exp4", "coulomb = [0.5, 1.5]\nhand_period = [0.9, 1.1]\n"))
    c = e4.plant["coulomb"]
    assert e4.uncertainty == {"coulomb": (0.5 * c, 1.5 * c)}  # the circle has no 1-DOF form
