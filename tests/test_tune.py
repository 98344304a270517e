"""``psmc-tuner tune`` (issue 14, part 3): the optimum of a small discrete case equals the
exhaustive grid's, tuned.toml passes the preset check, --resume goes on from the journal,
Ctrl-C leaves tune.json with the trials so far, bad input is one line and exit status 2."""

from __future__ import annotations

import itertools
import json

import numpy as np
import pytest

from app.cli import main as cli_main
from app.io.presets import load_preset
from app.robust import tune
from app.robust import uncertainty as unc


def _setup(budget, steps=0, over=("K", "m"), holdout=6):
    p = load_preset("exp1-rubber")
    box = unc.make_box(p, ["mass:6:10", "coulomb:5:15"])
    s = unc.make_samples(p, box, 6, seed=0)
    return tune.TuneSetup(p, box, s, over, (0.25, 4.0), "psmc2+aff", 1.5, budget, 0, holdout,
                          steps)


def test_tuner_finds_the_optimum_of_an_exhaustive_grid(tmp_path):
    setup = _setup(budget=45, steps=4)
    grid = np.geomspace(0.25, 4.0, 4)
    exhaustive = {}
    for k, m in itertools.product(grid, grid):
        res = tune.evaluate(setup, {"K": float(k), "m": float(m)}, "serial")
        exhaustive[(float(k), float(m))] = tune.objective(res, "psmc2+aff")[0]
    best_point = min(exhaustive, key=exhaustive.get)
    assert len(set(exhaustive.values())) > 4  # the landscape is not flat
    data = tune.run_tune(setup, tmp_path, executor="serial", progress=False)
    assert data["best"]["value"] == exhaustive[best_point]
    assert (data["best"]["scales"]["K"], data["best"]["scales"]["m"]) == best_point
    assert len(data["trials"]) == 45


def test_tuned_toml_passes_the_preset_check_and_holds_the_best_gains(tmp_path, capsys):
    setup = _setup(budget=6)
    data = tune.run_tune(setup, tmp_path, executor="serial", progress=False)

    assert cli_main(["preset", "check", str(tmp_path / "tuned.toml")]) == 0
    assert "OK" in capsys.readouterr().out
    assert data["trials"][0]["scales"] == {"K": 1.0, "m": 1.0}  # trial 0: the preset's gains
    tp = load_preset(tmp_path / "tuned.toml")
    sc = data["best"]["scales"]
    assert tp.gains.K == setup.preset.gains.K * sc["K"]
    assert tp.virtual_object.m == setup.preset.virtual_object.m * sc["m"]
    assert tp.gains.L == setup.preset.gains.L and tp.uncertainty == setup.box
    on_disk = json.loads((tmp_path / "tune.json").read_text())
    assert on_disk["best"] == json.loads(json.dumps(data["best"]))
    h = on_disk["holdout"]
    assert h["samples"] == 6 and 0.0 <= h["tuned"] <= 1.0 and 0.0 <= h["preset"] <= 1.0
    held = tune.holdout_samples(setup)
    tuning = {tuple(v) for v in setup.samples.values}
    assert not any(tuple(v) in tuning for v in held.values)  # fresh samples
    assert (tmp_path / "convergence.png").stat().st_size > 5_000


def test_ctrl_c_leaves_tune_json_and_resume_goes_on(tmp_path):
    setup = _setup(budget=7)

    def stop_after_three(study, trial):
        if trial.number == 2:
            raise KeyboardInterrupt

    data = tune.run_tune(setup, tmp_path, executor="serial", progress=False,
                         on_trial=stop_after_three)
    assert data["interrupted"]
    on_disk = json.loads((tmp_path / "tune.json").read_text())
    assert [t["number"] for t in on_disk["trials"]] == [0, 1, 2] and on_disk["interrupted"]
    first = on_disk["trials"]
    done = tune.run_tune(setup, tmp_path, resume=True, executor="serial", progress=False)
    assert [t["number"] for t in done["trials"]] == list(range(7))
    assert done["trials"][:3] == first and "holdout" in done
    # the same seed without --resume starts afresh and gives the same first trials
    again = tune.run_tune(setup, tmp_path / "b", executor="serial", progress=False)
    assert [t["scales"] for t in again["trials"][:3]] == [t["scales"] for t in first]


@pytest.mark.parametrize("args, words", [
    (["--budget", "0"], "--budget 0"),
    (["--over", "K,X"], "--over 'X'"),
    (["--range", "4:1"], "0 < LO < HI"),
    (["--samples", "0"], "--samples 0"),
    (["--vary", "mass:10:6"], "LO > HI"),
    (["--resume"], "no study"),
])
def test_bad_input_is_one_line_and_exit_2(args, words, tmp_path, capsys):
    argv = ["--vary", "mass:6:10", *args, "--out", str(tmp_path / "o"), "--no-progress"]
    assert tune.main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert words in err and len(err.splitlines()) == 1
