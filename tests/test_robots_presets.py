"""Every robot the README offers starts with every shipped preset (issue 7: ``--robot panda``
did not start: ``q0 must have 7 entries for panda, got 6``)."""

from __future__ import annotations

import time
import urllib.request

import numpy as np
import pytest
from browser_util import ServerProcess

from app.io.presets import for_robot, list_presets, load_preset
from app.sim import Simulation
from plants.arm import load_robot

ROBOTS = ("ur5", "ur10", "panda")


@pytest.mark.parametrize("robot", ROBOTS)
def test_every_shipped_preset_runs_on_every_robot(robot):
    nv = load_robot(robot)[0].nv
    sim = Simulation(load_preset("default"), robot=robot)
    for name in list_presets():
        sim.apply_preset(load_preset(name))
        assert sim.preset.plant["robot"] == robot, name
        dof = 1 if sim.mode == "base_joint" else nv
        assert sim.dof == dof, name
        for field in ("K", "F"):
            assert np.size(getattr(sim.gains, field)) in (1, dof), (name, field)
        sim.advance(0.05)
        snap = sim.snapshot()
        for lane in snap["lanes"]:
            assert not lane["diverged"], (robot, name)
            assert np.all(np.isfinite(lane["q"])), (robot, name)


def test_for_robot_fits_per_joint_values_and_drops_the_robots_own():
    ur5 = load_preset("exp4")
    panda = for_robot(ur5, "panda")
    assert panda.plant["robot"] == "panda" and "q0" not in panda.plant
    K5, K7 = np.asarray(ur5.gains.K), np.asarray(panda.gains.K)
    assert K7.shape == (7,)
    assert np.array_equal(K7[:6], K5) and K7[6] == K5[-1]  # padded with the last joint's value
    assert len(panda.plant["coulomb"]) == 7
    assert for_robot(ur5, "ur5") is ur5 and for_robot(ur5) is ur5  # the same robot: unchanged
    back = for_robot(panda, "ur5")
    assert np.array_equal(np.asarray(back.gains.K), K5)  # cut back to six joints
    one_dof = for_robot(load_preset("exp1-pole"), "panda")  # Exp. I on the base joint
    assert one_dof.plant == {**one_dof.plant, "kind": "arm", "robot": "panda",
                             "mode": "base_joint"}


def test_cli_serve_robot_panda_answers():
    with ServerProcess("--robot", "panda") as srv:
        html = urllib.request.urlopen(srv.url, timeout=10).read().decode()
        assert "<html" in html.lower(), srv.log_text()
        deadline = time.monotonic() + 60
        log = ""
        while "web app on http://" not in log and time.monotonic() < deadline:
            assert srv.proc.poll() is None, srv.log_text()  # it must not exit
            time.sleep(0.2)
            log = srv.log_path.read_text(errors="replace")
        assert "web app on http://" in log and "entries for panda" not in log, log
