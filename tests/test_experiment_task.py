"""``psmc-tuner experiment task``: Exp. IV's circle with the task-space virtual object.

Figures of the 12 s run (UR5, after the 2 s fade-in), measured when this was written:

=============  =========  =========  ==========  ===============  ======
scheme         path RMS   peak ‖f‖   RMS ‖f‖     drift max        held
=============  =========  =========  ==========  ===============  ======
task PSMC2     8.7 mm     19.6 N     11.9 N      4.4°             0.00
task PSMC      153 mm     100 N      88.8 N      100°             0.18
task SPID      319 mm     100 N      92.1 N      180°             0.23
joint PSMC2    1.6 mm     4.6 N      2.1 N       10.3°            -
Jᵀ PSMC2       7.8 mm     15.5 N     11.2 N      1.9°             -
Jᵀ PSMC        62 mm      100 N      48.6 N      91°              -
=============  =========  =========  ==========  ===============  ======
"""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest

from app.cli import EXPERIMENTS
from app.experiments import task
from app.run import task_kernel

pytestmark = pytest.mark.skipif(not task_kernel.AVAILABLE, reason="numba is not installed")
NAMES = ("PSMC2+AFF", "PSMC+AFF", "SPID+AFF")


@pytest.fixture(scope="module")
def result():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # Table I's J > H²/4
        return task.run(duration=6.0, progress=False)


def test_psmc2_draws_the_circle_in_task_space_and_the_others_lose_it(result):
    m = result.metrics["circle"]
    assert m["PSMC2+AFF"]["path_rms"] < 0.02
    assert m["PSMC2+AFF"]["f_peak"] < 40.0
    assert m["PSMC2+AFF"]["held"] == 0.0
    for name in ("PSMC+AFF", "SPID+AFF"):
        assert m[name]["path_rms"] > 3 * m["PSMC2+AFF"]["path_rms"], name
        assert m[name]["f_rms"] > 3 * m["PSMC2+AFF"]["f_rms"], name


def test_task_space_keeps_the_orientation_that_joint_space_lets_drift(result):
    t, j = result.metrics["circle"]["PSMC2+AFF"], result.metrics["circle_joint_space"]["PSMC2+AFF"]
    assert t["drift_rms_deg"] < 0.5 * j["drift_rms_deg"]
    assert t["drift_max_deg"] < 10.0


def test_transpose_jacobian_form_orders_the_schemes_the_same_way(result):
    m = result.metrics["circle_transpose_jacobian"]
    assert m["PSMC2+AFF"]["path_rms"] < 0.02 and m["PSMC2+AFF"]["drift_max_deg"] < 10.0
    assert m["SPID+AFF"]["path_rms"] > 3 * m["PSMC2+AFF"]["path_rms"]
    # in 6 s PSMC+AFF still draws the circle here (it loses it after ~8 s), less smoothly
    assert m["PSMC+AFF"]["f_roughness"] > 2 * m["PSMC2+AFF"]["f_roughness"]
    assert max(m["PSMC2+AFF"][f"sat_j{j}"] for j in (1, 2, 3)) > 0.05  # the joints' bound acts


def test_bounds_hold(result):
    F = np.asarray(result.params["gains"]["F"])
    for group in result.traces.values():
        for tr in group:
            assert np.all(np.abs(tr.tau) <= F * (1 + 1e-12))


def test_cli_writes_task_png_and_json(tmp_path):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        code = task.main(["--duration", "0.6", "--no-progress", "--out", str(tmp_path)])
    assert code == 0
    png, js = tmp_path / "task.png", tmp_path / "task.json"
    assert png.stat().st_size > 10_000
    data = json.loads(js.read_text())
    assert data["experiment"] == "task"
    for group in task.GROUPS:
        assert set(data["metrics"][group]) == set(NAMES)
        for m in data["metrics"][group].values():
            for key in ("path_rms", "f_peak", "f_rms", "f_roughness", "drift_max_deg",
                        "drift_rms_deg", "sat_j1", "sat_j6"):
                assert np.isfinite(m[key])
    assert data["params"]["task_object"]["m_t"] == task.TASK_OBJECT.m_t


def test_cli_refuses_bad_input():
    assert task.main(["--duration", "-1"]) == 2


def test_console_script_knows_the_experiment():
    assert "task" in EXPERIMENTS
