"""The web app's panel in process (``TunerApp`` on a free port, rerun off), driven through its
GUI handles and a websocket client that sends what a browser tab sends: the sliders, tab
edits and refusals, compare lanes, scenarios, modes, the environment, the display thread."""

from __future__ import annotations

import time

import numpy as np
import pytest
from app_util import assert_same_gains, joint_values, lane_snap, uuid
from browser_util import wait_until

from app.sim import SimEvent

PAPER_GAINS = dict(K=6e4, B=1e3, L=9e4, M=10.0, H=0.4, J=0.04, F=20.0)  # Sec. VI, 1-DOF
TABLE_I_MAX = dict(K=1e5, B=600.0, L=3e4, M=8.0, H=0.2, J=0.04, F=25.0)  # Table I, arm
TABLE_I_MIN_F = 7.0
#: SI units of each gain: translational (1-DOF) and rotational (joint space) reading.
UNITS = dict(K=("N/m", "N·m/rad"), B=("N·s/m", "N·m·s/rad"), L=("N/(m·s)", "N·m/(rad·s)"),
             M=("kg", "kg·m²"), H=("s",), J=("s²",), F=("N", "N·m"))


def test_app_panel_sliders_are_the_papers_gains(tuner):
    """Sliders labelled K B L M H J F with their joint unit ("K [N·m/rad]"), hints with
    units, ranges that cover the paper's 1-DOF values and Table I, showing the gains in
    force."""
    app, sim = tuner.app, tuner.sim
    assert list(app.sliders) == ["K", "B", "L", "M", "H", "J", "F"]
    for name, s in app.sliders.items():
        assert s.label == f"{name} [{UNITS[name][-1]}]"
        for unit in UNITS[name]:
            assert unit in (s.hint or ""), f"{name}: hint lacks the unit {unit}: {s.hint!r}"
        for v in (PAPER_GAINS[name], TABLE_I_MAX[name]):
            assert s.min <= v <= s.max, f"{name} slider [{s.min}, {s.max}] misses {v}"
        assert s.value == pytest.approx(joint_values(getattr(sim.gains, name), sim.dof).max())
    assert app.sliders["F"].min <= TABLE_I_MIN_F


def test_app_slider_changes_gain_from_the_next_step(tuner):
    """Moving the F slider bounds |tau| from the next sample; with a joint selected the K
    slider edits only that joint."""
    app, sim = tuner.app, tuner.sim
    sim.hand_displacement = [0.05, 0.0, 0.0]
    sim.advance(0.05)
    assert np.abs(lane_snap(sim)["tau"]).max() > 3.0
    F_before = joint_values(sim.gains.F, sim.dof)
    app.sliders["F"].value = 3.0  # "all joints": every joint scaled, the largest to 3
    F_new = F_before * (3.0 / F_before.max())
    np.testing.assert_allclose(joint_values(sim.gains.F, sim.dof), F_new, rtol=1e-15)
    np.testing.assert_allclose(joint_values(sim.lanes[0].lane.servo.gains.F, sim.dof), F_new,
                               rtol=1e-15)
    sim.single_step(1)
    tau = lane_snap(sim)["tau"]
    assert np.all(np.abs(tau) <= F_new * (1 + 1e-12))
    assert np.any(np.isclose(np.abs(tau), F_new, rtol=1e-12))  # the new bounds act at once
    options = app.joint_dropdown.options
    assert len(options) == 1 + sim.dof  # "all joints" + one per joint
    K_before = joint_values(sim.gains.K, sim.dof)
    app.joint_dropdown.value = options[3]  # third joint
    assert app.sliders["K"].value == pytest.approx(K_before[2])  # shows that joint's value
    app.sliders["K"].value = 4321.0
    K = joint_values(sim.gains.K, sim.dof)
    assert K[2] == 4321.0
    np.testing.assert_array_equal(np.delete(K, 2), np.delete(K_before, 2))
    np.testing.assert_array_equal(joint_values(sim.lanes[0].lane.servo.gains.K, sim.dof), K)


def test_app_tab_edits_apply_refusals_notify_and_other_tabs_follow(tuner):
    """A slider edit from one tab reaches the simulation and is pushed to a second tab; an
    out-of-range number is refused with a one-line notification naming the field, the
    gain stays, and the slider snaps back."""
    sim, app = tuner.sim, tuner.app
    tab_a, tab_b = tuner.client(), tuner.client()
    k = uuid(app.sliders["K"])
    tab_a.set_gui(k, 12300.0)
    wait_until(lambda: joint_values(sim.gains.K, sim.dof).max() == 12300.0, 20,
               "K from the tab")
    wait_until(lambda: 12300.0 in tab_b.gui_values(k), 20, "the other tab to see K")
    for name, bad in (("K", -5.0), ("F", 0.0), ("B", -1.0), ("K", 1e9), ("J", 5.0)):
        before = sim.gains
        n = len(tab_a.notifications())
        tab_a.set_gui(uuid(app.sliders[name]), bad)
        wait_until(lambda: len(tab_a.notifications()) > n, 20, f"the refusal of {name}={bad}")
        title, body = tab_a.notifications()[-1]
        assert name in body and "\n" not in body, (title, body)
        assert_same_gains(sim.gains, before)
        shown = float(np.clip(joint_values(getattr(sim.gains, name), sim.dof).max(),
                              app.sliders[name].min, app.sliders[name].max))
        wait_until(lambda: app.sliders[name].value == shown, 20,
                   f"the {name} slider to snap back to {shown}")
    assert joint_values(sim.gains.K, sim.dof).max() == 12300.0
    # number inputs too: virtual mass must be > 0
    m_before = np.array(sim.virtual_object.m, dtype=float)
    n = len(tab_a.notifications())
    tab_a.set_gui(uuid(app.vo_numbers["m"]), 0.0)
    wait_until(lambda: len(tab_a.notifications()) > n, 20, "the refusal of m = 0")
    assert "m" in tab_a.notifications()[-1][1]
    np.testing.assert_array_equal(sim.virtual_object.m, m_before)


def test_app_compare_three_arms_one_hand_and_a_diverging_lane_pauses_alone(tuner):
    """Compare switch: three labelled lanes in a row, same gains, one hand applied to each
    relative to its own base. A lane whose state goes non-finite is paused with a
    notification and a reset button; the others keep running and the server keeps
    answering (a new tab connects, edits still apply)."""
    sim, app = tuner.sim, tuner.app
    app.compare_checkbox.value = True
    assert [sl.name for sl in sim.lanes] == ["PSMC2+AFF", "PSMC+AFF", "SPID+AFF"]
    offsets = np.array([sl.offset for sl in sim.lanes])
    assert len({tuple(o) for o in offsets}) == 3
    assert np.ptp(offsets[:, 2]) == 0.0  # in a row on the floor
    app.sliders["F"].value = 17.5  # all joints: scaled, the largest to 17.5
    for sl in sim.lanes:
        np.testing.assert_array_equal(joint_values(sl.lane.servo.gains.F, sim.dof),
                                      joint_values(sim.gains.F, sim.dof))
        assert joint_values(sl.lane.servo.gains.F, sim.dof).max() == 17.5
    tab = tuner.client()
    d = np.array([0.0, 0.04, 0.0])
    tab.drag("/hand", [app.home_world() + d], end=False)
    wait_until(lambda: sim.hand_displacement is not None, 20, "the hand target")
    for sl in sim.lanes:
        np.testing.assert_allclose(sl.plant.hand_target - sl.home_tool, d, atol=1e-9)
    sim.advance(0.1)
    q_before = [sl.plant.q.copy() for sl in sim.lanes]
    count_before = [sl.history.count for sl in sim.lanes]

    victim = sim.lanes[1]
    victim.plant.q = np.full_like(victim.plant.q, np.nan)  # fault injection
    sim.advance(0.1)
    snap = sim.snapshot()
    assert [lane["diverged"] for lane in snap["lanes"]] == [False, True, False]
    for i in (0, 2):
        assert sim.lanes[i].history.count == count_before[i] + 100
        assert np.all(np.isfinite(sim.lanes[i].plant.q))
        assert not np.array_equal(sim.lanes[i].plant.q, q_before[i])  # still moving
    assert victim.history.count <= count_before[1] + 1  # paused
    wait_until(lambda: any(t == "Lane diverged" and "PSMC+AFF" in b
                           for t, b in tab.notifications()), 20, "the divergence notification")
    wait_until(lambda: app.lane_reset_buttons[1].visible, 20, "the lane's reset button")
    assert not app.lane_reset_buttons[0].visible
    # the server still answers
    late = tuner.client()
    wait_until(lambda: late.received_frames > 0, 20, "a new tab to get the scene")
    late.set_gui(uuid(app.sliders["K"]), 33300.0)
    wait_until(lambda: joint_values(sim.gains.K, sim.dof).max() == 33300.0, 20,
               "an edit after divergence")
    late.click(uuid(app.lane_reset_buttons[1]))
    wait_until(lambda: not sim.lanes[1].diverged, 20, "the lane reset")
    assert np.all(np.isfinite(sim.lanes[1].plant.q))
    n = sim.lanes[1].history.count
    sim.advance(0.05)
    assert sim.lanes[1].history.count == n + 50
    assert not any(lane["diverged"] for lane in sim.snapshot()["lanes"])


def test_app_scripted_scenario_from_the_panel_moves_the_arm(tuner):
    """Pick "Exp IV" and press start: the scripted hand draws its circle and the arm
    follows, while before it the arm sat still."""
    sim, app = tuner.sim, tuner.app
    q0 = sim.lanes[0].plant.q.copy()
    sim.advance(0.5)
    np.testing.assert_allclose(sim.lanes[0].plant.q, q0, atol=1e-9)
    label = next(k for k in app.scenario_dropdown.options if "IV" in k)
    app.scenario_dropdown.value = label
    app.scenario_button.value = True  # "start scenario"
    assert sim.scenario.hand_motion == "circle" and sim.playing
    assert sim.t == 0.0  # restarted from rest
    targets = []
    for _ in range(15):
        sim.advance(0.1)
        targets.append(lane_snap(sim)["hand_target"].copy())
    assert np.ptp(np.array(targets), axis=0).max() > 0.02  # the hand target travels
    dq = np.abs(sim.lanes[0].plant.q - q0).max()
    assert dq > 1e-2, f"the arm moved only {dq:.2e} rad"
    app.stop_script_button.value = True
    assert sim.scenario.hand_motion == "none"


def test_app_base_joint_mode_moves_only_the_base(tuner):
    """Base-joint mode (Exp. I-III on the arm): one servo coordinate; the hand turns the
    base joint and every other joint stays locked."""
    sim, app = tuner.sim, tuner.app
    label = next(k for k in app.mode_dropdown.options if "base" in k)
    app.mode_dropdown.value = label
    assert sim.mode == "base_joint" and sim.dof == 1
    assert len(app.joint_dropdown.options) == 1
    q0 = sim.lanes[0].plant.q.copy()
    sim.hand_displacement = [0.0, 0.05, 0.0]
    sim.advance(0.3)
    q = sim.lanes[0].plant.q
    active = lane_snap(sim)["active_joints"]
    assert list(active) == [0]
    assert abs(q[0] - q0[0]) > 1e-3
    np.testing.assert_allclose(q[1:], q0[1:], atol=1e-12)
    app.sliders["K"].value = 5000.0
    assert np.all(joint_values(sim.gains.K, sim.dof) == 5000.0)


def test_app_environment_from_the_panel_stops_the_arm(tuner):
    """The hand pushes the tool 0.15 m through where the panel's wall is: with the
    environment "none" the tool passes that plane; with "wall" chosen in the panel it
    stops at it and the contact force appears (robot -> wall, into it: f_env . n < 0)."""
    sim, app = tuner.sim, tuner.app
    app.env_dropdown.value = "wall"
    env = sim.environment
    assert env["kind"] == "wall"
    p0 = np.asarray(env["point"], float)
    n = np.asarray(env["normal"], float) / np.linalg.norm(env["normal"])

    def push() -> tuple[float, float]:
        """Min signed distance of the tool to the plane [m], min f_env . n [N] over 1 s."""
        sim.reset()
        gap = float(n @ (sim.lanes[0].home_tool - p0))
        assert gap > 0.0, "the tool starts on the free side"
        sim.hand_displacement = -n * (gap + 0.15)
        dist, fn = [], []
        for _ in range(100):
            sim.advance(0.01)
            dist.append(float(n @ (lane_snap(sim)["tool"] - p0)))
            fn.append(float(n @ sim.lanes[0].plant.f_env))
        return min(dist), min(fn)

    d_wall, f_wall = push()
    assert d_wall > -0.05, f"the tool went {-d_wall:.3f} m into the wall"
    assert f_wall < -50.0, f"contact force along the normal only {f_wall:.1f} N"
    app.env_dropdown.value = "none"
    assert sim.environment["kind"] == "none"
    d_free, f_free = push()
    assert d_free < -0.08 and f_free == 0.0, (d_free, f_free)


def test_app_display_thread_draws_only_while_a_tab_is_open(tuner):
    """With no tab connected the display thread leaves the scene alone (it still turns
    simulation events into notifications); a tab connecting gets frames again."""
    app, sim = tuner.app, tuner.sim
    frames = []
    refresh = app.refresh

    def counted():
        frames.append(time.monotonic())
        return refresh()

    app.refresh = counted  # the display thread calls self.refresh()
    time.sleep(0.5)  # ~15 frames at 30 Hz if it drew without a tab
    assert frames == []

    sim.events.put(SimEvent("diverged", "lane X diverged (test)", "X"))
    wait_until(lambda: ("Lane diverged", "lane X diverged (test)") in app.messages, 10,
               "the event to become a notification")
    tuner.client()
    wait_until(lambda: len(frames) >= 3, 20, "frames once a tab is open")
