"""The web app's task-space mode, headless through app.sim.Simulation (issue 10)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from app.io.presets import PresetError, load_preset, parse_preset, preset_to_toml
from app.run import task_kernel
from app.run.task_space import TaskSpaceLane
from app.sim import MODES, Simulation
from controllers import GainError

pytestmark = pytest.mark.skipif(not task_kernel.AVAILABLE, reason="numba is not installed")


def _drag(sim: Simulation, d, seconds: float = 2.5, every: float = 0.01) -> np.ndarray:
    """Put the hand ``d`` [m] from the home tool point; tool path relative to the start.

    With Exp. III/IV's stiff hand (1000 N/m, 30 N·s/m, 100 N), the drag these comparisons
    were written for: the default preset's lighter grip (issue 8) makes every drag slow
    and nearly straight, in either space."""
    sim.set_hand(stiffness=1000.0, damping=30.0, max_force=100.0)
    sl = sim.lanes[0]
    x0 = np.array(sl.plant.tool_position())
    sim.hand_displacement = d
    path = []
    for _ in range(int(round(seconds / every))):
        sim.advance(every)
        path.append(sim.snapshot()["lanes"][0]["tool"] - x0)
    return np.array(path)


def _lateral(path: np.ndarray, axis: np.ndarray) -> tuple[float, float]:
    """(travel along ``axis`` at the end, largest distance from the line)."""
    along = path @ axis
    off = path - along[:, None] * axis
    return float(along[-1]), float(np.max(np.linalg.norm(off, axis=1)))


def test_a_10_cm_drag_along_x_moves_the_tool_along_x():
    """Acceptance: task space, PSMC2+AFF with the default gains, hand 10 cm along x."""
    sim = Simulation()
    assert sim.variant == "psmc2+aff"
    sim.set_mode("task_space")
    assert sim.mode == "task_space" and isinstance(sim.lanes[0].lane, TaskSpaceLane)
    travel, lateral = _lateral(_drag(sim, [0.1, 0.0, 0.0]), np.array([1.0, 0.0, 0.0]))
    assert travel == pytest.approx(0.1, abs=0.005)
    assert lateral <= 0.1 * travel


def test_the_same_drag_in_joint_space_swings_off_the_line():
    """Why task space: the joint-space object lets the tool swing along joint arcs."""
    sim = Simulation()
    assert sim.mode == "joint_space"
    travel, lateral = _lateral(_drag(sim, [0.1, 0.0, 0.0]), np.array([1.0, 0.0, 0.0]))
    assert lateral > 0.1 * abs(travel)


@pytest.mark.parametrize("d", [[0.0, 0.08, 0.0], [0.0, 0.0, 0.08], [0.05, -0.05, 0.04]])
def test_drags_in_other_directions_are_straight_too(d):
    sim = Simulation()
    sim.set_mode("task_space")
    axis = np.asarray(d) / np.linalg.norm(d)
    travel, lateral = _lateral(_drag(sim, d), axis)
    assert travel == pytest.approx(np.linalg.norm(d), rel=0.05)
    assert lateral <= 0.1 * travel


def test_ghost_is_the_ik_configuration_and_the_object_pose_is_reported():
    sim = Simulation()
    sim.set_mode("task_space")
    _drag(sim, [0.05, 0.0, 0.0], seconds=0.3)
    snap = sim.snapshot()["lanes"][0]
    lane = sim.lanes[0].lane
    np.testing.assert_array_equal(snap["q_d"], lane.q_d)
    x_d, R_d = snap["object_pose"]
    xq, Rq = lane.ik.pose(snap["q_d"])
    assert np.linalg.norm(x_d - xq) < 1e-3 and np.linalg.norm(R_d - Rq) < 1e-2
    assert np.linalg.norm(snap["q_d"] - snap["q"]) > 0  # the ghost leads the arm
    sim.set_mode("joint_space")
    assert sim.snapshot()["lanes"][0]["object_pose"] is None


def test_mode_switches_round_trip_and_keep_the_task_parameters():
    sim = Simulation()
    assert "task_space" in MODES
    sim.set_mode("task_space")
    sim.set_task_object(m_t=60.0, b_r=3.0)
    assert np.all(sim.lanes[0].lane.admittance.m_t == 60.0)
    sim.set_mode("base_joint")
    assert sim.mode == "base_joint" and sim.dof == 1
    sim.set_mode("task_space")
    assert sim.mode == "task_space" and sim.dof == 6
    adm = sim.lanes[0].lane.admittance
    assert np.all(adm.m_t == 60.0) and np.all(adm.b_r == 3.0)
    sim.set_mode("joint_space")
    assert sim.mode == "joint_space" and not isinstance(sim.lanes[0].lane, TaskSpaceLane)
    assert sim.virtual_object.m_t == 60.0  # kept while unused


def test_task_object_sliders_are_live_and_refuse_bad_values():
    sim = Simulation()
    sim.set_mode("task_space")
    x0 = np.array(sim.lanes[0].plant.tool_position())
    sim.set_task_object(m_t=400.0, b_t=2000.0)
    sim.hand_displacement = [0.1, 0.0, 0.0]
    sim.advance(0.3)
    slow = sim.snapshot()["lanes"][0]["tool"][0] - x0[0]
    with pytest.raises(GainError, match="m_t"):
        sim.set_task_object(m_t=0.0)
    with pytest.raises(GainError, match="b_r"):
        sim.set_task_object(b_r=-1.0)
    assert np.all(sim.lanes[0].lane.admittance.m_t == 400.0)
    sim2 = Simulation()
    sim2.set_mode("task_space")
    sim2.hand_displacement = [0.1, 0.0, 0.0]
    sim2.advance(0.3)
    fast = sim2.snapshot()["lanes"][0]["tool"][0] - x0[0]
    assert 0 < slow < 0.5 * fast


def test_revert_to_preset_in_task_space_keeps_the_mode():
    sim = Simulation()
    sim.set_mode("task_space")
    sim.set_task_object(m_t=90.0)
    sim.set_gains(K=1000.0)
    sim.revert_to_preset()
    assert sim.mode == "task_space" and isinstance(sim.lanes[0].lane, TaskSpaceLane)
    assert np.all(sim.lanes[0].lane.admittance.m_t == sim.loaded_preset.virtual_object.m_t)
    sim.advance(0.1)


def test_compare_mode_runs_three_task_space_lanes():
    sim = Simulation()
    sim.set_mode("task_space")
    sim.set_compare(True)
    assert sim.mode == "task_space"
    assert [type(sl.lane) for sl in sim.lanes] == [TaskSpaceLane] * 3
    assert [sl.variant for sl in sim.lanes] == ["psmc2+aff", "psmc+aff", "spid+aff"]
    homes = [np.array(sl.plant.tool_position()) for sl in sim.lanes]
    sim.set_hand(stiffness=1000.0, damping=30.0, max_force=100.0)  # as in _drag
    sim.hand_displacement = [0.05, 0.0, 0.0]
    sim.advance(1.0)
    for sl, x0 in zip(sim.lanes, homes):
        assert sl.plant.tool_position()[0] - x0[0] > 0.02, sl.name
        assert not sl.diverged


def test_variant_swap_in_task_space_starts_the_servo_on_q_d():
    sim = Simulation()
    sim.set_mode("task_space")
    sim.hand_displacement = [0.05, 0.0, 0.0]
    sim.advance(0.2)
    sim.set_variant("psmc+aff")
    lane = sim.lanes[0].lane
    np.testing.assert_array_equal(lane.servo.pd1, lane.q_d)
    sim.advance(0.5)
    assert not sim.lanes[0].diverged


def test_presets_carry_the_mode_and_parameters_through_export_and_import():
    sim = Simulation()
    sim.set_mode("task_space")
    sim.set_task_object(m_t=[30.0, 40.0, 50.0], b_t=150.0, m_r=0.3, b_r=1.5)
    text = preset_to_toml(sim.to_preset())  # what Export writes
    assert 'space = "task"' in text
    imported = parse_preset(text, source="export.toml")  # what Import reads
    assert imported == sim.to_preset()
    vo = imported.virtual_object
    assert vo.space == "task" and np.array_equal(vo.m_t, [30.0, 40.0, 50.0])
    assert (vo.b_t, vo.m_r, vo.b_r) == (150.0, 0.3, 1.5)
    other = Simulation()
    other.apply_preset(imported)
    assert other.mode == "task_space"
    adm = other.lanes[0].lane.admittance
    np.testing.assert_array_equal(adm.m_t, [30.0, 40.0, 50.0])
    assert np.all(adm.b_r == 1.5)


def test_preset_validation_of_the_task_space():
    base = load_preset("default").to_dict()
    for bad, match in [({"space": "cartesian"}, "space"), ({"m_t": 0.0}, "m_t"),
                       ({"b_r": [1.0, 2.0]}, "b_r"), ({"grasp_offset": [0.0, 1.0]}, "grasp"),
                       ({"m_tt": 1.0}, "m_t")]:
        data = dict(base, virtual_object={**base["virtual_object"], **bad})
        with pytest.raises(PresetError, match=match):
            parse_preset(preset_to_toml_dict(data))
    one_dof = load_preset("exp1-rubber").to_dict()
    one_dof["virtual_object"]["space"] = "task"
    with pytest.raises(PresetError, match="needs an arm"):
        parse_preset(preset_to_toml_dict(one_dof))
    base_joint = dataclasses.replace(load_preset("arm-base-joint")).to_dict()
    base_joint["virtual_object"]["space"] = "task"
    with pytest.raises(PresetError, match="every joint"):
        parse_preset(preset_to_toml_dict(base_joint))


def preset_to_toml_dict(data: dict) -> str:
    import tomli_w

    return tomli_w.dumps(data)
