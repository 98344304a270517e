"""The web app's ``Simulation`` headless (``advance``): loop semantics, refusals, divergence,
and its real-time clock (play / pause, sleeping until a block is due, missed samples)."""

from __future__ import annotations

import time

import numpy as np
import pytest
from app_util import assert_same_gains, joint_values, lane_snap
from browser_util import wait_until

from app.sim import Simulation


@pytest.fixture(scope="module")
def shared_sim():
    """One Simulation for the refusal tests: a refused value changes nothing, so they can
    share it (a wrongly accepted one fails its own test first)."""
    s = Simulation()
    yield s
    s.stop()


def test_sim_default_is_one_ur5_lane_at_rest(sim):
    """Default: one PSMC2+AFF lane, 6 servo coordinates; with nobody touching the arm
    (gravity compensated, no hand) it stays exactly where it started."""
    assert [sl.variant for sl in sim.lanes] == ["psmc2+aff"]
    assert sim.dof == 6 and sim.mode == "joint_space"
    q0 = lane_snap(sim)["q"].copy()
    sim.advance(0.3)
    snap = lane_snap(sim)
    np.testing.assert_allclose(snap["q"], q0, atol=1e-9)
    np.testing.assert_array_equal(snap["f_hand"], 0.0)
    assert snap["hand_target"] is None


def test_sim_advance_steps_whole_samples(sim):
    """advance(s) steps round(s/dt) samples; history holds one sample per step, dt apart."""
    dt = sim.dt
    sim.advance(0.25)
    assert sim.k == round(0.25 / dt)
    assert sim.t == pytest.approx(0.25, abs=1e-12)
    sim.single_step(3)
    assert sim.k == round(0.25 / dt) + 3
    h = sim.history(seconds=1.0)[sim.lanes[0].name]
    assert len(h["t"]) == sim.k
    np.testing.assert_allclose(np.diff(h["t"]), dt, rtol=1e-9)
    assert h["tau"].shape == (sim.k, sim.dof)


def test_sim_hand_pulls_the_tool_and_release_zeroes_the_force(sim):
    """hand_displacement d puts the hand target at home_tool + d; the spring force appears
    (robot->hand sign: f_hand = -K_h d at rest), the tool follows the hand, and releasing
    (None) makes the hand force exactly zero from the next sample."""
    home = sim.lanes[0].home_tool.copy()
    d = np.array([0.05, 0.0, 0.0])
    sim.hand_displacement = d
    np.testing.assert_array_equal(sim.hand_displacement, d)
    sim.single_step(1)
    snap = lane_snap(sim)
    np.testing.assert_allclose(snap["hand_target"], home + d, atol=1e-12)
    k_h = sim.hand.get("stiffness", 1000.0)
    np.testing.assert_allclose(snap["f_hand"], -k_h * d, rtol=0.02, atol=0.5)
    along = []
    for _ in range(100):  # 1 s (the default preset's hand is a light grip)
        sim.advance(0.01)
        along.append(float((lane_snap(sim)["tool"] - home) @ (d / np.linalg.norm(d))))
    assert max(along) > 0.5 * np.linalg.norm(d), f"tool moved only {max(along):.4f} m along d"
    sim.hand_displacement = None
    sim.single_step(1)
    snap = lane_snap(sim)
    assert snap["hand_target"] is None
    np.testing.assert_array_equal(snap["f_hand"], 0.0)


def test_sim_gain_change_applies_from_the_next_step(sim):
    """While the hand drags the arm the servo saturates at F = 20; after set_gains(F=2) the
    very next sample already obeys |tau| <= 2, on every lane's servo."""
    sim.hand_displacement = [0.05, 0.0, 0.0]
    sim.advance(0.05)
    assert np.abs(lane_snap(sim)["tau"]).max() > 2.0 + 1e-9
    g = sim.set_gains(F=2.0)
    assert np.all(joint_values(g.F, sim.dof) == 2.0)
    assert np.all(joint_values(sim.gains.F, sim.dof) == 2.0)
    for sl in sim.lanes:
        assert np.all(joint_values(sl.lane.servo.gains.F, sim.dof) == 2.0)
    sim.single_step(1)
    tau = lane_snap(sim)["tau"]
    assert np.abs(tau).max() <= 2.0 + 1e-12
    assert np.isclose(np.abs(tau).max(), 2.0)  # still saturated, at the new bound
    # per joint: only that joint's value changes
    K_before = joint_values(sim.gains.K, sim.dof)
    g = sim.set_gains(joint=2, K=1234.0)
    K = joint_values(g.K, sim.dof)
    assert K[2] == 1234.0
    np.testing.assert_array_equal(np.delete(K, 2), np.delete(K_before, 2))
    np.testing.assert_array_equal(joint_values(sim.lanes[0].lane.servo.gains.K, sim.dof), K)


@pytest.mark.parametrize("kwargs, field", [
    (dict(K=-1.0), "K"), (dict(F=0.0), "F"), (dict(B=float("nan")), "B"),
    (dict(Q=1.0), "Q"), (dict(joint=6, K=1.0), "joint"), (dict(L="abc"), "L"),
])
def test_sim_refuses_bad_gains_and_changes_nothing(shared_sim, kwargs, field):
    sim = shared_sim
    before = sim.gains
    with pytest.raises(ValueError) as info:
        sim.set_gains(**kwargs)
    msg = str(info.value)
    assert field in msg and "\n" not in msg
    assert_same_gains(sim.gains, before)
    assert_same_gains(sim.lanes[0].lane.servo.gains, before)


def test_sim_refuses_bad_panel_values_and_changes_nothing(shared_sim):
    """Virtual object, hand, speed, hand displacement, scenario, environment, mode and
    variant: each refusal is a one-line ValueError naming the field; state unchanged."""
    sim = shared_sim
    vo, hand, env, speed = sim.virtual_object, sim.hand, sim.environment, sim.speed
    scenario, variant = sim.scenario, sim.variant
    cases = [
        (lambda: sim.set_virtual_object(m=0.0), "m"),
        (lambda: sim.set_virtual_object(b=-1.0), "b"),
        (lambda: sim.set_hand(stiffness=-1.0), "stiffness"),
        (lambda: sim.set_hand(max_force=0.0), "max_force"),
        (lambda: setattr(sim, "speed", 0.0), "speed"),
        (lambda: setattr(sim, "hand_displacement", [np.nan, 0.0, 0.0]), "hand"),
        (lambda: sim.set_scenario(hand_motion="zigzag"), "hand_motion"),
        (lambda: sim.set_environment(kind="lava"), "kind"),
        (lambda: sim.set_mode("sideways"), "mode"),
        (lambda: sim.set_variant("pid"), "pid"),
    ]
    for call, field in cases:
        with pytest.raises(ValueError) as info:
            call()
        assert field in str(info.value) and "\n" not in str(info.value), str(info.value)
    np.testing.assert_array_equal(sim.virtual_object.m, vo.m)
    np.testing.assert_array_equal(sim.virtual_object.b, vo.b)
    assert sim.hand == hand and sim.environment == env and sim.speed == speed
    assert sim.scenario == scenario and sim.variant == variant
    assert sim.hand_displacement is None
    # the live virtual object kept too
    np.testing.assert_array_equal(joint_values(sim.lanes[0].lane.admittance.m, sim.dof),
                                  joint_values(vo.m, sim.dof))


def test_sim_loop_order_p_read_before_the_plant_steps(sim):
    """At sample k the lane records p(k) as read before tau(k) is applied (app.run.loop order):
    the recorded p of the last step is the position before it, not after."""
    sim.hand_displacement = [0.05, 0.0, 0.0]
    sim.advance(0.05)  # moving now
    p_before = sim.lanes[0].plant.position().copy()
    sim.single_step(1)
    h = sim.history(seconds=0.01)[sim.lanes[0].name]
    np.testing.assert_array_equal(h["p"][-1], p_before)
    assert not np.array_equal(sim.lanes[0].plant.position(), p_before)


def test_sim_scenario_f_d_schedule_reaches_the_lane(sim):
    """Exp I's switching desired force: f_d = -8 on [0, 0.5) s, -3 on [0.5, 1) s."""
    sim.set_scenario(kind="exp1", f_d_switch=(-8.0, -3.0), f_d_period=0.5)
    assert sim.t == 0.0
    sim.advance(1.0)
    h = sim.history(seconds=2.0)[sim.lanes[0].name]
    t, f_d = h["t"], h["f_d"][:, 0]
    np.testing.assert_array_equal(f_d[t < 0.5 - 1e-9], -8.0)
    np.testing.assert_array_equal(f_d[(t > 0.5 + 1e-9) & (t < 1.0 - 1e-9)], -3.0)


def test_sim_divergence_is_an_event_and_reset_recovers(sim):
    """A non-finite state pauses the lane and queues one "diverged" event naming it;
    advancing further neither raises nor steps it; reset brings it back at rest."""
    sl = sim.lanes[0]
    sim.advance(0.01)
    sl.plant.v = np.full_like(sl.plant.v, np.inf)  # fault injection
    sim.advance(0.05)
    assert sl.diverged
    events = sim.drain_events()
    assert [(e.kind, e.lane) for e in events] == [("diverged", sl.name)]
    assert "\n" not in events[0].message
    count = sl.history.count
    sim.advance(0.05)
    assert sl.history.count == count and sim.drain_events() == []
    assert sim.snapshot()["lanes"][0]["diverged"]
    sim.reset()
    assert not sl.diverged and sim.t == 0.0
    assert np.all(np.isfinite(sl.plant.q)) and np.all(sl.plant.v == 0.0)
    sim.advance(0.05)
    assert sl.history.count == 50 and not sl.diverged


def test_sim_real_time_thread_plays_and_pauses(sim):
    """start() + play() advances time in the background; pause() freezes it."""
    sim.start()
    sim.play()
    wait_until(lambda: sim.t > 0.1, 20, "the sim thread to advance time")
    sim.pause()
    # a block already being stepped when pause() returns may still finish; after the
    # thread has seen the pause (its real-time factor drops to 0) time stands still
    wait_until(lambda: sim.realtime_factor == 0.0, 5, "the thread to notice the pause")
    time_at_pause = sim.t
    time.sleep(0.2)  # an observation window, not a speed requirement
    assert sim.t == time_at_pause
    sim.stop()


def test_sim_thread_sleeps_until_a_block_is_due(sim):
    """Playing in real time, the thread wakes about twice per block (one wait, one block
    stepped), it does not poll: a 0.1 ms poll would wake it dozens of times per block."""
    ticks = []
    tick = sim.clock._tick

    def counted():
        ticks.append(sim.k)
        tick()

    sim.clock._tick = counted  # the thread calls self._tick()
    sim.start()
    sim.play()
    wait_until(lambda: sim.t > 0.3, 20, "the sim thread to advance time")
    sim.pause()
    sim.stop()
    blocks = sim.k / sim.config.block_steps
    assert blocks >= 30
    assert len(ticks) <= 4 * blocks + 10, f"{len(ticks)} wake-ups for {blocks:.0f} blocks"


def test_missed_samples_count_the_current_run_only(shared_sim):
    """Samples dropped while an old run could not keep up (e.g. while new lanes were being
    built for a compare switch) are not charged to the run that a reset starts."""
    sim = shared_sim
    sim.missed_steps = 1234
    sim.reset()
    assert sim.missed_steps == 0 and sim.t == 0.0


def test_set_virtual_object_of_one_joint_keeps_the_others(sim):
    """``set_virtual_object(joint=j, ...)`` (the Map and Robust tabs' "load into sliders")
    changes joint j's m or b only; each lane's admittance runs the new values."""
    import numpy as np

    before = sim.virtual_object
    m0 = np.broadcast_to(np.asarray(before.m, float), (sim.dof,)).copy()
    b0 = np.broadcast_to(np.asarray(before.b, float), (sim.dof,)).copy()
    sim.set_virtual_object(joint=0, m=2.5)
    m, b = np.asarray(sim.virtual_object.m, float), np.asarray(sim.virtual_object.b, float)
    expected = m0.copy()
    expected[0] = 2.5
    np.testing.assert_array_equal(np.broadcast_to(m, (sim.dof,)), expected)
    np.testing.assert_array_equal(np.broadcast_to(b, (sim.dof,)), b0)
    for sl in sim.lanes:
        np.testing.assert_array_equal(np.broadcast_to(sl.lane.admittance.m, (sim.dof,)),
                                      expected)
