"""Drag and feel (issue 8): the 18 headless drags of the default preset end at rest.

Through ``app.sim.Simulation`` as the web app runs it: the hand is put 10, 25 or
50 cm from the tool's home along ±x, ±y, ±z (``hand_displacement``), held 2 s, released,
then 6 s pass. At the end every joint is within its URDF limits (±0.02 rad), no joint's
torque is saturated, the virtual object is back on the robot (|p_d − q| < 0.02 rad) and
no lane diverged. PSMC2+AFF and PSMC+AFF do this; SPID+AFF does not (README, "Dragging the
arm": its integral winds up while saturated and it ends in a limit cycle), which this test
records as well, since showing it is the point of the comparison.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from app.sim import Simulation

DRAGS = [(d, axis, sign) for d in (0.10, 0.25, 0.50) for axis in range(3) for sign in (1, -1)]
#: 50 cm along +x is beyond the UR5's 0.85 m, 50 cm down is 25 cm under the floor.
UNREACHABLE = {(0.5, 0, 1), (0.5, 2, -1)}
HOLD, REST = 2.0, 6.0


def hold_and_release(sim: Simulation, d: float, axis: int, sign: int):
    """From rest: the hand ``d`` along ``sign``·``axis`` for HOLD s, then REST s released.
    Returns the displacement and lane 0's snapshots at the release and at the end."""
    sim.reset()
    disp = np.zeros(3)
    disp[axis] = sign * d
    sim.hand_displacement = disp
    sim.advance(HOLD)
    held = sim.snapshot()["lanes"][0]
    sim.hand_displacement = None
    sim.advance(REST)
    return disp, held, sim.snapshot()["lanes"][0]


def drag(sim: Simulation, variant: str, d: float, axis: int, sign: int) -> dict:
    """One drag from rest; what the acceptance looks at, at the end."""
    sim.set_variant(variant)
    disp, held, lane = hold_and_release(sim, d, axis, sign)
    sl = sim.lanes[0]
    plant, q = sl.plant, lane["q"]
    return {
        "within_limits": bool(np.all(q >= plant.lower - 0.02) and np.all(q <= plant.upper + 0.02)),
        "saturated": bool(lane["saturated"].any()),
        "gap": float(np.abs(sl.lane.admittance.p_d - q).max()),
        "diverged": bool(lane["diverged"]),
        "speed": float(np.abs(plant.v).max()),
        "hold_error": float(np.linalg.norm(held["tool"] - held["home_tool"] - disp)),
    }


def at_rest(r: dict) -> bool:
    return r["within_limits"] and not r["saturated"] and r["gap"] < 0.02 and not r["diverged"]


@pytest.fixture(scope="module")
def sim():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # Table I's J > H²/4 warns
        s = Simulation()  # the default preset
    yield s
    s.stop()


@pytest.mark.slow
@pytest.mark.parametrize("variant", ["psmc2+aff", "psmc+aff"])
def test_every_drag_ends_at_rest(sim, variant):
    results = {dr: drag(sim, variant, *dr) for dr in DRAGS}
    failed = {dr: r for dr, r in results.items() if not at_rest(r)}
    assert not failed, failed
    # while held the tool is where the hand is, unless the target cannot be reached
    reachable = [r["hold_error"] for dr, r in results.items() if dr not in UNREACHABLE]
    assert np.median(reachable) < 0.02 and max(reachable) < 0.1, reachable
    assert results[(0.5, 2, -1)]["hold_error"] > 0.2  # the floor held the tool up


@pytest.mark.slow
def test_spid_is_the_scheme_that_does_not_come_to_rest(sim):
    """SPID+AFF: saturated, its integral winds up; after most drags it is still moving
    6 s after the release (it never saturates without a drag: the first check)."""
    sim.set_variant("spid+aff")
    sim.reset()
    sim.advance(2.0)
    assert not sim.snapshot()["lanes"][0]["saturated"].any()
    results = [drag(sim, "spid+aff", *dr) for dr in DRAGS]
    restless = [r for r in results if not at_rest(r)]
    assert len(restless) >= len(DRAGS) // 2
    assert all(not r["diverged"] and r["within_limits"] for r in results)


@pytest.mark.slow
def test_every_drag_ends_at_rest_in_task_space():
    """The same 18 drags with the task-space virtual object (issue 10's mode, its default
    object 40 kg, 200 N·s/m): at the end every joint rests within its limits, unsaturated,
    on the IK's target (|q_d − q| < 0.02 rad), and while held the tool moved toward the
    hand along the drag (a straight, slow follow: the heavy object)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sim = Simulation()
    sim.set_mode("task_space")
    try:
        for d, axis, sign in DRAGS:
            disp, held, lane = hold_and_release(sim, d, axis, sign)
            moved = held["tool"] - held["home_tool"]
            plant, q = sim.lanes[0].plant, lane["q"]
            where = f"{d * 100:.0f} cm along {'+' if sign > 0 else '-'}{'xyz'[axis]}"
            assert not lane["diverged"], where
            assert np.all(q >= plant.lower - 0.02) and np.all(q <= plant.upper + 0.02), where
            assert not lane["saturated"].any(), (where, lane["saturated"])
            assert np.abs(lane["q_d"] - q).max() < 0.02, where
            assert np.abs(plant.v).max() < 1e-3, where
            along = moved @ disp / d
            assert along > 0.4 * min(d, 0.25), (where, moved)  # toward the hand
            if (d, axis, sign) not in UNREACHABLE:  # straight (beyond reach it bends)
                assert np.linalg.norm(moved - along * disp / d) < 0.1 * d, (where, moved)
    finally:
        sim.stop()


@pytest.mark.slow
def test_task_space_pull_far_out_of_reach_held_long_does_not_fold_the_arm():
    """50 cm along +x (past the UR5's reach), held 5 s, then let go. Near the stretched
    arm's singularity the IK is damped; the object must follow what the IK reaches every
    sample. When it did not, its lead grew past the hold tolerance, was snapped away and
    grew again: a hold every few samples, each a kink in q_d (|Δ²q_d| ~ 3e-4 rad) that
    the acceleration feedforward (M/T² = 8e6) turned into ±F on every joint. The arm
    then folded onto the floor and stayed there with the elbow saturated."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sim = Simulation()
    sim.set_mode("task_space")
    try:
        lane = sim.lanes[0].lane
        sim.hand_displacement = [0.5, 0.0, 0.0]
        q_d, kinks, damped = [], 0.0, 0
        for _ in range(5000):
            sim.single_step(1)
            q_d.append(lane.q_d.copy())
            damped += lane.damping > 0.0
            if len(q_d) >= 3:
                kinks = max(kinks, float(np.abs(q_d[-1] - 2 * q_d[-2] + q_d[-3]).max()))
                q_d.pop(0)
        assert damped > 500  # the pull reached the damped region
        assert kinks < 2e-5, kinks
        held = sim.snapshot()["lanes"][0]
        assert held["tool"][0] - held["home_tool"][0] > 0.15  # stretched toward the hand
        sim.hand_displacement = None
        sim.advance(REST)
        lane_snap = sim.snapshot()["lanes"][0]
        assert not lane_snap["saturated"].any(), lane_snap["saturated"]
        assert np.abs(lane_snap["q_d"] - lane_snap["q"]).max() < 0.02
        assert np.abs(sim.lanes[0].plant.v).max() < 1e-3
    finally:
        sim.stop()
