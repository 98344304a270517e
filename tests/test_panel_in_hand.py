"""The panel in a user's hands (issue 17), without a browser.

* Plots: :func:`app.server.plot_range.y_range` gives constant and near-constant signals a
  y range of at least the signal's minimum span (uPlot's own auto range threw in its tick
  code and froze the plot), and the app's plots carry it.
* exp4 stops at its duration: played (or advanced) for 300 s it pauses once at 12 s,
  marked finished, no lane diverged; play goes on past it. Scenarios without a scripted
  hand (free, Exp. I / II's force schedules) play on. The long-run finding the README
  states (the wrist drifts in the hand's null space until joint 3 saturates and its
  unlimited virtual object runs away) is checked too.
* Notices and state: a diverged lane's notification is closed when the lane is reset; a
  mode switch says it restarted the lanes; the coloured play / pause button is the state
  in force; the task-space folder shows only in task space.
* Units: gain labels carry their joint unit; the hint and the refusal state one range;
  the readout says when τ at rest is friction being held.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from browser_util import FakeViserClient, wait_until

from app.io.presets import for_robot, load_preset
from app.server.panel_ranges import GAIN_SLIDERS, JOINT_UNITS, gain_range_text
from app.server.plot_range import KEEP_SHARE, MIN_SPAN, nice_step, y_range
from app.sim import Simulation


# ------------------------------------------------------------------------------ plot ranges
@pytest.mark.parametrize("level", [0.0, -0.048, 4.4, -1234.5])
@pytest.mark.parametrize("wiggle", [0.0, 1e-15, 1e-9])
def test_a_constant_or_near_constant_signal_gets_the_minimum_span(level, wiggle):
    rng = np.random.default_rng(1)
    y = level + wiggle * rng.standard_normal(500)
    lo, hi = y_range([y], MIN_SPAN["tau"])
    assert hi - lo >= MIN_SPAN["tau"]
    assert lo <= y.min() and y.max() <= hi
    # ticks on 1/2/5 x 10^k steps: at most ~10 distinct labels, none repeated
    step = nice_step(hi - lo)  # (the range reaches EDGE steps past its outer ticks)
    ticks = step * np.arange(math.ceil(lo / step), math.floor(hi / step) + 1)
    assert 3 <= ticks.size <= 12
    decimals = max(0, -math.floor(math.log10(step)))  # as uPlot labels its increments
    labels = [f"{t:.{decimals}f}" for t in ticks]
    assert len(set(labels)) == len(labels), labels


def test_the_range_follows_the_data_and_is_kept_while_it_fits():
    a = np.linspace(-3.0, 5.0, 100)
    lo, hi = y_range([a, a * 0.5], 1.0)
    assert lo <= -3.0 and hi >= 5.0
    assert hi - lo <= 2.0 * 8.0  # padded, not blown up
    kept = y_range([a * 0.9], 1.0, current=(lo, hi))
    assert kept == (lo, hi)  # still fits: no new scale (viser rebuilds the chart on one)
    out = y_range([a + 20.0], 1.0, current=(lo, hi))
    assert out != (lo, hi) and out[0] <= 17.0 and out[1] >= 25.0
    tiny = y_range([np.full(10, 1.0)], 0.02, current=(lo, hi))
    assert tiny != (lo, hi)  # far under KEEP_SHARE of the range in force: re-fitted
    assert tiny[1] - tiny[0] < KEEP_SHARE * (hi - lo)


def test_nan_and_empty_data_keep_a_range():
    assert y_range([np.full(5, np.nan)], 1.0, current=(0.0, 2.0)) == (0.0, 2.0)
    lo, hi = y_range([], 1.0)
    assert hi - lo == pytest.approx(1.0)
    with pytest.raises(ValueError):
        y_range([np.zeros(3)], 0.0)


# ------------------------------------------------------------------------------ exp4 plays
def test_exp4_played_for_300_s_stops_at_its_duration_without_diverging():
    preset = load_preset("exp4")
    sim = Simulation(preset)
    sim.play()
    sim.advance(300.0)
    assert sim.finished and not sim.playing
    assert sim.t == pytest.approx(preset.scenario.duration, abs=sim.dt / 2)
    assert not any(sl.diverged for sl in sim.lanes)
    events = sim.drain_events()
    assert [e.kind for e in events] == ["finished"]
    assert f"{preset.scenario.duration:g} s" in events[0].message
    # play goes on past the duration (once finished, it does not stop again), reset re-arms
    sim.advance(1.0)
    assert sim.t == pytest.approx(preset.scenario.duration + 1.0, abs=sim.dt / 2)
    sim.reset()
    assert not sim.finished and sim.t == 0.0


@pytest.mark.parametrize("name", ["default", "exp1-pole"])
def test_a_free_hand_or_a_force_schedule_plays_on(name):
    sim = Simulation(for_robot(load_preset(name), "ur5"))
    assert sim.scenario.hand_motion == "none" and sim.scenario_end is None
    sim.advance(sim.scenario.duration + 0.5)
    assert not sim.finished
    assert sim.t == pytest.approx(sim.scenario.duration + 0.5)


def test_exp4_long_run_the_wrist_drifts_until_joint_3_loses_its_virtual_object():
    """The README's long-run finding, on the preset's PSMC2+AFF lane played past its
    duration: for 100 s joint 3 follows its virtual object within 0.2 rad while the wrist
    (joint 4) drifts by more than 0.5 rad in the hand's null space (the joint-space virtual
    object has no spring); by 125 s joint 3's gap exceeds 1 rad (saturated, unlimited)."""
    sim = Simulation(load_preset("exp4"))
    sim.finished = True  # play past the duration
    q4_0 = float(sim.lanes[0].plant.q[3])
    worst = 0.0
    for _ in range(10):
        sim.advance(10.0)
        h = sim.history(10.0)[sim.lanes[0].name]
        worst = max(worst, float(np.abs(h["p"][:, 2] - h["p_d"][:, 2]).max()))
    assert worst < 0.2
    assert abs(float(sim.lanes[0].plant.q[3]) - q4_0) > 0.5
    sim.advance(25.0)
    h = sim.history(10.0)[sim.lanes[0].name]
    assert float(np.abs(h["p"][:, 2] - h["p_d"][:, 2]).max()) > 1.0


# ------------------------------------------------------------------------------ the app
class Client(FakeViserClient):
    KEEP = FakeViserClient.KEEP + ("RemoveNotificationMessage",)


@pytest.fixture
def tuner(tuner_app):
    with tuner_app(start_thread=False) as app:
        yield app


def test_a_diverged_lanes_notice_is_closed_when_the_lane_is_reset(tuner):
    sim = tuner.sim
    with Client(tuner.server.get_port()) as tab:
        wait_until(lambda: tuner.server.get_clients(), 20, "the tab to connect")
        with sim._lock:
            sim._diverge(sim.lanes[0], "test: made to diverge")
        for ev in sim.drain_events():
            tuner._notify_event(ev)
        wait_until(lambda: any(t == "Lane diverged" for t, _ in tab.notifications()), 20,
                   "the diverged notice")
        shown = [m["uuid"] for m in tab.messages if m["type"] == "NotificationShowMessage"
                 and m["props"]["title"] == "Lane diverged"]
        tuner.update_readouts(sim.snapshot())  # still diverged: the notice stays
        assert tuner.lane_notices
        sim.reset()
        tuner.update_readouts(sim.snapshot())
        assert not tuner.lane_notices
        wait_until(lambda: any(m["type"] == "RemoveNotificationMessage"
                               and m["uuid"] in shown for m in tab.messages), 20,
                   "the notice to be removed")


def test_the_coloured_button_is_the_state_in_force(tuner):
    sim = tuner.sim
    sim.play()
    tuner.update_readouts(sim.snapshot())
    assert tuner.play_button.color == "green" and tuner.pause_button.color == "gray"
    assert "playing" in tuner.play_button.label
    sim.pause()
    tuner.update_readouts(sim.snapshot())
    assert tuner.play_button.color == "gray" and tuner.pause_button.color == "orange"
    assert "paused" in tuner.pause_button.label


def test_a_finished_scenario_says_so_in_the_status(tuner):
    sim = tuner.sim
    sim.apply_preset(for_robot(load_preset("exp3"), "ur5"))
    sim.advance(sim.scenario.duration + 1.0)
    assert sim.finished
    tuner.update_readouts(sim.snapshot())
    assert "finished" in tuner.status.content


def test_a_mode_switch_says_the_lanes_restarted_and_folders_follow_the_mode(tuner):
    assert not tuner.task_folder.visible and tuner.vo_folder.visible
    tuner.messages.clear()
    tuner.mode_dropdown.value = "task space"
    tuner.controller_tab._on_mode(None)
    assert tuner.sim.mode == "task_space"
    bodies = [b for t, b in tuner.messages if t == "Mode switched"]
    assert bodies and "t = 0" in bodies[0] and "restarted" in bodies[0]
    assert tuner.task_folder.visible and not tuner.vo_folder.visible


def test_gain_labels_carry_units_and_hint_and_refusal_state_one_range(tuner):
    for name, s in tuner.sliders.items():
        assert s.label == f"{name} [{JOINT_UNITS[name]}]"
        assert gain_range_text(name) in s.hint
    assert "inf" not in gain_range_text("K").split(";")[0]  # the panel's own range first
    lo, hi, _ = GAIN_SLIDERS["K"]
    k_before = float(np.max(tuner.sim.gains.K))
    for typed in (-5.0, hi * 2.5, math.inf):
        tuner.messages.clear()
        tuner.sliders["K"].value = typed  # what a client's box sends
        tuner.guarded(lambda e: tuner.controller_tab._on_gain("K", e))(
            type("E", (), {"target": tuner.sliders["K"], "client": None})())
        (title, body), = tuner.messages
        assert title == "Refused"
        assert gain_range_text("K") in body and f"stays {k_before:g}" in body
        assert "larger" not in body
        assert float(np.max(tuner.sim.gains.K)) == k_before
        assert tuner.sliders["K"].value == k_before  # the box shows the value in force


def test_the_readout_says_when_tau_at_rest_is_friction_being_held(tuner):
    sim = tuner.sim
    tuner.update_readouts(sim.snapshot())
    assert "friction" not in tuner.readout.content  # at rest with τ = 0: nothing to say
    sim.hand_displacement = (0.0, 0.08, 0.0)
    sim.advance(2.0)
    sim.hand_displacement = None
    sim.advance(6.0)
    tau = sim.snapshot()["lanes"][0]["tau"]
    coulomb = sim.lanes[0].plant.coulomb
    held = [j for j in range(6) if 0.05 < abs(tau[j]) <= coulomb[j] * (1 + 1e-3)]
    assert held  # released and settled: the integral's torque rests against friction
    tuner.update_readouts(sim.snapshot())
    assert "friction being held" in tuner.readout.content
    assert f"joint {', '.join(str(j + 1) for j in held)} " in tuner.readout.content


def test_loading_a_map_cell_on_the_arm_says_what_where_and_in_which_units(tuner):
    """Joint-space arm: the cell's K and L go to joint 1 (× the arc radius²); the sliders
    switch to joint 1 so they show what was loaded, and the message says both units."""
    tab, sim = tuner.map_tab, tuner.sim
    assert tuner.joint_dropdown.value == "all joints"
    for axis, (name, lo, hi, n) in (("x", ("K", 2e4, 6e4, 2)), ("y", ("L", 2e4, 6e4, 2))):
        tab.axis_dropdowns[axis].value = name
        tab.low_numbers[axis].value, tab.high_numbers[axis].value = lo, hi
        tab.count_numbers[axis].value = n
    tab.duration_number.value = 0.3
    tab._on_compute(None)
    try:
        wait_until(lambda: not tab.busy, 180, "the map to finish")
        res = tab.result
        r = float(tab.preset.plant["radius"])
        tuner.messages.clear()
        tab.load_cell(1, 0)
        k, ell = res.x.values[1] * r * r, res.y.values[0] * r * r
        assert float(np.ravel(sim.gains.K)[0]) == pytest.approx(k)
        assert tuner.joint_dropdown.value.startswith("1 ")
        assert tuner.sliders["K"].value == pytest.approx(round(k / 100.0) * 100.0, abs=100.0)
        (title, body), = [(t, b) for t, b in tuner.messages if t == "Map cell loaded"]

        def grouped(x):
            return f"{x:,.0f}".replace(",", " ")

        assert "joint 1" in body
        assert f"K {grouped(k)} N·m/rad ({grouped(res.x.values[1])} N/m at the tool's arc)" \
            in body
        assert f"L {grouped(ell)} N·m/(rad·s) ({grouped(res.y.values[0])} N/(m·s)" in body
    finally:
        tab.close()
