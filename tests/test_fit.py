"""Fit: the plant's parameters from logs made by the project's own plants.

The logs come from ``app.logs.record`` on the preset's plant with *known* parameters (not
the preset's: the fit starts from the preset as its prior), and, for the acceptance, with
what a real robot adds that the fit does not model: sensor noise, a one-sample lag of the
measurements and Stribeck friction. Each is written as CSV and as MCAP and read back.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib  # type: ignore[no-redef]

from app.cli import main as cli
from app.io.presets import load_preset, parse_preset
from app.logs import read_log
from app.logs.csvlog import write_csv
from app.logs.fit import fit, prepare, write_outputs
from app.logs.mcaplog import write_mcap
from app.logs.record import RecordOptions, record

TRUE_1DOF = {"mass": 7.3, "coulomb": 8.0, "viscous": 6.5}
TRUE_UR5 = {
    "rotor_inertia": [5e-4, 7e-4, 5.5e-4, 9e-5, 7e-5, 6e-5],
    "coulomb": [3.6, 5.0, 2.4, 0.8, 1.2, 0.9],
    "viscous": [1.5, 2.0, 1.2, 0.3, 0.25, 0.2],
}
REAL = dict(noise_q=1e-5, noise_v=1e-3, delay=1)


def _with_plant(preset, values):
    plant = dict(preset.plant)
    plant.update({k: (tuple(v) if isinstance(v, list) else v) for k, v in values.items()})
    return preset.replace(plant=plant)


def _rel(est, true):
    return np.abs(np.asarray(est, float) - np.asarray(true, float)) / np.asarray(true, float)


def test_clean_1dof_log_recovers_the_plant_exactly():
    """No noise, no lag, Coulomb friction: the fit's replay is the plant's law, so the fit
    lands on the true values (to the optimiser's tolerance), far from the prior."""
    prior = load_preset("exp1-pole")
    log = record(_with_plant(prior, TRUE_1DOF), RecordOptions(duration=5.0))
    res = fit(prepare(log, prior), ["mass", "coulomb", "viscous"], delay=None)
    assert res.delay == 0
    for name, true in TRUE_1DOF.items():
        assert res.estimate[name][0] == pytest.approx(true, rel=1e-5), name
    assert res.rms_fit < 1e-6 * res.rms_prior


def test_clean_ur5_log_recovers_every_joint_exactly():
    prior = load_preset("default")
    truth = _with_plant(prior, TRUE_UR5)
    log = record(truth, RecordOptions(duration=3.0))
    res = fit(prepare(log, prior), ["rotor_inertia", "coulomb", "viscous"], delay=0)
    g2 = float(prior.plant.get("gear_ratio", 100.0)) ** 2
    np.testing.assert_allclose(res.estimate["rotor_inertia"] / g2, TRUE_UR5["rotor_inertia"],
                               rtol=1e-5)
    np.testing.assert_allclose(res.estimate["coulomb"], TRUE_UR5["coulomb"], rtol=1e-5)
    np.testing.assert_allclose(res.estimate["viscous"], TRUE_UR5["viscous"], rtol=1e-5)


def _real_logs(tmp_path_factory, preset, true_plant, duration, stribeck, folder):
    """The prior ``preset`` and a real-looking log (:data:`REAL`, Stribeck friction) of its
    plant set to ``true_plant``, written as CSV and as MCAP under a fresh ``folder``."""
    prior = load_preset(preset)
    truth = _with_plant(prior, true_plant)
    log = record(truth, RecordOptions(duration=duration, stribeck=stribeck, **REAL))
    d = tmp_path_factory.mktemp(folder)
    return prior, {"csv": write_csv(log, d / "log.csv"), "mcap": write_mcap(log, d / "log.mcap")}


def _problem(logs, fmt):
    """The prior of a ``_real_logs`` pair and the fit problem of its log in format ``fmt``."""
    prior, paths = logs
    return prior, prepare(read_log(paths[fmt]), prior)


@pytest.fixture(scope="module")
def real_1dof_logs(tmp_path_factory):
    return _real_logs(tmp_path_factory, "exp1-pole", TRUE_1DOF, 20.0, (1.5, 0.01), "logs1")


@pytest.fixture(scope="module")
def real_ur5_logs(tmp_path_factory):
    return _real_logs(tmp_path_factory, "default", TRUE_UR5, 12.0, (1.5, 0.02), "logs6")


@pytest.mark.parametrize("fmt", ["csv", "mcap"])
def test_1dof_fit_on_a_real_looking_log(real_1dof_logs, fmt, tmp_path):
    prior, prob = _problem(real_1dof_logs, fmt)
    res = fit(prob, ["mass", "coulomb", "viscous"])
    print(f"\n1-DOF {fmt}: " + ", ".join(
        f"{k} {res.estimate[k][0]:.4g} (true {v:g})" for k, v in TRUE_1DOF.items()))
    assert res.delay == 1  # the lag is found
    assert _rel(res.estimate["mass"], TRUE_1DOF["mass"]) < 0.05
    assert _rel(res.estimate["coulomb"], TRUE_1DOF["coulomb"]) < 0.15
    assert _rel(res.estimate["viscous"], TRUE_1DOF["viscous"]) < 0.15
    # the prior was off by more than the tolerance: the fit moved
    assert _rel(prior.plant["mass"], TRUE_1DOF["mass"]) > 0.3

    paths_out = write_outputs(prob, res, tmp_path, figure=(fmt == "csv"))
    text = paths_out["toml"].read_text()
    data = tomllib.loads(text)
    unc = data.pop("uncertainty")
    assert set(unc) == {"mass", "coulomb", "viscous"}
    for name, (lo, hi) in unc.items():
        est = res.estimate[name][0]
        assert lo < est < hi and hi - lo == pytest.approx(4 * res.sigma[name][0], rel=1e-6)
        assert data["plant"][name] == pytest.approx(est)
    # the whole file is a preset whose [uncertainty] is the robust tuner's box
    fitted = parse_preset(text)
    assert fitted.plant["mass"] == pytest.approx(res.estimate["mass"][0])
    assert set(fitted.uncertainty) == set(unc)
    for name, (lo, hi) in unc.items():
        assert list(fitted.uncertainty[name]) == pytest.approx([lo, hi])
    doc = json.loads(paths_out["json"].read_text())
    assert doc["estimate"]["mass"][0] == pytest.approx(res.estimate["mass"][0])
    assert doc["delay_samples"] == 1
    if fmt == "csv":
        assert paths_out["png"].stat().st_size > 10_000


@pytest.mark.parametrize("fmt", ["csv", "mcap"])
def test_ur5_fit_per_joint_on_a_real_looking_log(real_ur5_logs, fmt, tmp_path):
    prior, prob = _problem(real_ur5_logs, fmt)
    res = fit(prob, ["rotor_inertia", "coulomb", "viscous"])
    g2 = float(prior.plant.get("gear_ratio", 100.0)) ** 2
    rot = res.estimate["rotor_inertia"] / g2
    print(f"\nUR5 {fmt}: rotor {np.round(rot * 1e4, 4)} e-4 (true {TRUE_UR5['rotor_inertia']}), "
          f"coulomb {np.round(res.estimate['coulomb'], 3)}, "
          f"viscous {np.round(res.estimate['viscous'], 3)}")
    assert res.delay == 1
    assert np.all(_rel(rot, TRUE_UR5["rotor_inertia"]) < 0.05), rot
    assert np.all(_rel(res.estimate["coulomb"], TRUE_UR5["coulomb"]) < 0.15)
    assert np.all(_rel(res.estimate["viscous"], TRUE_UR5["viscous"]) < 0.15)
    out = write_outputs(prob, res, tmp_path, figure=False)
    data = tomllib.loads(out["toml"].read_text())
    unc = data["uncertainty"]
    assert set(unc) == {"rotor_inertia", "coulomb", "viscous"}
    for name, (lo, hi) in unc.items():  # dimensionless scales around the written values
        assert 0.0 <= lo < 1.0 < hi
    np.testing.assert_allclose(data["plant"]["rotor_inertia"], rot)
    assert "armature" not in data["plant"]


def test_window_clustered_sigma_agrees_with_the_bootstrap_and_margin_widens(real_1dof_logs,
                                                                             tmp_path):
    """Two independent estimates of the same spread: the sandwich over windows and refits
    on resampled windows agree within a factor of 2 (the plain s²(JᵀJ)⁻¹ is ~20x smaller)."""
    prior, prob = _problem(real_1dof_logs, "csv")
    names = ["mass", "coulomb", "viscous"]
    jac = fit(prob, names, delay=1)
    boot = fit(prob, names, delay=1, bootstrap=16, seed=2)
    for n in names:
        ratio = jac.sigma[n][0] / boot.sigma[n][0]
        assert 0.5 < ratio < 2.0, (n, ratio)
    out = write_outputs(prob, jac, tmp_path, figure=False, margin=0.15)
    unc = tomllib.loads(out["toml"].read_text())["uncertainty"]
    for n in names:
        est = jac.estimate[n][0]
        assert unc[n] == pytest.approx([0.85 * est, 1.15 * est])  # 15 % > 2σ here


def test_the_loop_fit_then_robust_then_tune_then_export(real_1dof_logs, tmp_path):
    """README's loop on a fitted preset: `robust` samples the fitted box (its [uncertainty]
    read through the loader), `tune` returns a preset that loads, and the YAML export of it
    loads back with the same gains."""
    prior, prob = _problem(real_1dof_logs, "csv")
    res = fit(prob, ["mass", "coulomb", "viscous"])
    fitted_path = write_outputs(prob, res, tmp_path / "fit", figure=False, margin=0.15)["toml"]
    box = load_preset(str(fitted_path)).uncertainty
    assert set(box) == {"mass", "coulomb", "viscous"}
    assert cli(["robust", "--preset", str(fitted_path), "--samples", "12", "--duration", "1",
                "--out", str(tmp_path / "robust")]) == 0
    doc = json.loads((tmp_path / "robust" / "robust.json").read_text())
    assert doc["samples"] == 12
    for name, (lo, hi) in box.items():  # every sample inside the fitted box, corners reached
        got = doc["values"][name]
        assert doc["box"][name]["lo"] == pytest.approx(lo)
        assert min(got) == pytest.approx(lo) and max(got) == pytest.approx(hi)
    assert cli(["tune", "--preset", str(fitted_path), "--over", "K,B", "--budget", "3",
                "--samples", "9", "--duration", "1", "--out", str(tmp_path / "tune")]) == 0
    tuned = load_preset(str(tmp_path / "tune" / "tuned.toml"))
    yaml_path = tmp_path / "tuned.yaml"
    assert cli(["preset", "export", str(tmp_path / "tune" / "tuned.toml"), str(yaml_path),
                "--format", "yaml"]) == 0
    back = load_preset(str(yaml_path))
    assert back.gains == tuned.gains
