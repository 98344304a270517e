"""Experiment IV (Sec. V-E, Fig. 9) in closed loop: the paper's claims, with margins.

Figures this asserts against (8 s run, UR5, metrics after the 2 s fade-in), measured when
the test was written:

=========  ==========  =========  =========  ===========  =======
scheme     path RMS    peak ‖f‖   RMS ‖f‖    RMS d‖f‖/dt  sat j3
=========  ==========  =========  =========  ===========  =======
PSMC2+AFF  1.6 mm      4.6 N      2.1 N      6 N/s        0.12
PSMC+AFF   1.6 mm      4.6 N      2.2 N      11 N/s       0.22
SPID+AFF   380 mm      100 N      81 N       183 N/s      1.00
=========  ==========  =========  =========  ===========  =======
"""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest

from app.experiments import exp4
from plants.hand import Circle


@pytest.fixture(scope="module")
def result():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # Table I's J > H²/4 warns, as the paper chose it
        return exp4.run(duration=8.0, progress=False)


def metrics(result, name):
    return result.metrics["circle"][name]


def test_spid_fails_to_follow_the_circle(result):
    """"With SPID+AFF, the experimenter was unable to draw a circular trajectory due to the
    resistive force from the robot": much larger path error and resisting force."""
    p2, sp = metrics(result, "PSMC2+AFF"), metrics(result, "SPID+AFF")
    assert sp["path_rms"] > 10 * p2["path_rms"]
    assert sp["path_rms"] > 0.03  # more than 30 % of the 0.1 m radius
    assert sp["f_rms"] > 10 * p2["f_rms"]


def test_psmc2_force_is_smoother_than_psmc(result):
    """"Smoother movement was achieved with PSMC2+AFF ... peaks in ‖f‖ with PSMC+AFF"."""
    p2, p1 = metrics(result, "PSMC2+AFF"), metrics(result, "PSMC+AFF")
    assert p2["f_roughness"] < 0.75 * p1["f_roughness"]


def test_torques_saturate_and_follow_the_hand(result):
    """The bound is reached (the experiment's point) while PSMC2+AFF still draws the circle."""
    for name in ("PSMC2+AFF", "PSMC+AFF", "SPID+AFF"):
        m = metrics(result, name)
        assert max(m["sat_j1"], m["sat_j2"], m["sat_j3"]) > 0.05, name
    assert metrics(result, "PSMC2+AFF")["path_rms"] < 0.01
    for tr in result.traces["circle"]:
        F = np.asarray(result.params["gains"]["F"])
        assert np.all(np.abs(tr.tau) <= F * (1 + 1e-12))


def test_cli_writes_json_png_rrd(tmp_path):
    out_json, out_png, out_rrd = tmp_path / "e4.json", tmp_path / "e4.png", tmp_path / "e4.rrd"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        code = exp4.main(["--duration", "0.5", "--no-progress", "--json", str(out_json),
                          "--png", str(out_png), "--rrd", str(out_rrd)])
    assert code == 0
    data = json.loads(out_json.read_text())
    assert set(data["metrics"]["circle"]) == {"PSMC2+AFF", "PSMC+AFF", "SPID+AFF"}
    assert data["params"]["circle"]["radius"] == 0.1
    assert out_png.stat().st_size > 20_000
    assert out_rrd.stat().st_size > 1_000


def test_cli_refuses_bad_duration(capsys):
    assert exp4.main(["--duration", "-1"]) == 2
    assert "duration" in capsys.readouterr().err


def test_circle_distance():
    c = Circle(center=(0.0, 0.0, 1.0), radius=0.1, normal=(0.0, 0.0, 1.0))
    x = np.array([[0.1, 0.0, 1.0], [0.0, 0.0, 1.0], [0.0, 0.13, 1.04]])
    np.testing.assert_allclose(exp4.circle_distance(x, c), [0.0, 0.1, 0.05], atol=1e-12)


def test_urdf_limits_on_the_virtual_object_leave_psmc_lanes_bit_for_bit(result):
    """Exp. IV runs the paper's unlimited (40). With the URDF limits on the virtual object
    (controllers.admittance) the PSMC2+AFF and PSMC+AFF lanes never reach them, so their
    traces are the same to the bit; SPID+AFF's virtual object, which runs tens of radians
    past the UR5's limits without them, stays inside."""
    assert result.params["virtual_object"]["limits"] == "none"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        limited = exp4.run(duration=8.0, progress=False, setup=exp4.exp4_setup(vo_limits=True))
    lanes = {tr.name: tr for tr in limited.traces["circle"]}
    free = {tr.name: tr for tr in result.traces["circle"]}
    for name in ("PSMC2+AFF", "PSMC+AFF"):
        for signal in ("p", "p_d", "tau", "f"):
            assert np.array_equal(getattr(lanes[name], signal), getattr(free[name], signal))
        assert limited.metrics["circle"][name] == result.metrics["circle"][name]
    lo, hi = exp4.Arm().lower, exp4.Arm().upper
    assert np.any(free["SPID+AFF"].p_d < lo) or np.any(free["SPID+AFF"].p_d > hi)
    assert np.all(lanes["SPID+AFF"].p_d >= lo) and np.all(lanes["SPID+AFF"].p_d <= hi)
