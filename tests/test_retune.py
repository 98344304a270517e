"""Bumpless retune (controllers/retune.py): K ×2 and L ×0.5 mid-contact in Exp. I.

With ``retune = "bumpless"`` τ at the switch equals what the old gains would have output at
that sample (a copy of the servo, old gains, same inputs); with the paper's law it jumps by
about ΔK·∇a/T + ΔL·a, as PSMC2's docstring says.
"""

from __future__ import annotations

import copy

import numpy as np
import pytest

from app.io.presets import (
    PresetError,
    build_lanes,
    load_preset,
    parse_preset,
    preset_to_toml,
    scenario_driver,
)
from app.sim import SimInputError, Simulation
from controllers import GainError, Gains, make_controller

SWITCH = 2250  # t = 2.25 s: f_d = -8 N, the robot pressing the pole, τ unsaturated


def _switch(mode: str, variant: str = "psmc2+aff", name: str = "exp1-pole"):
    pr = load_preset(name)
    lane = build_lanes(pr, variants=[variant])[0]
    lane.reset()
    lane.servo.set_retune(mode)
    g = lane.servo.gains
    for k in range(SWITCH):
        lane.step(k * pr.dt)
    old = copy.deepcopy(lane.servo)  # the old gains, the state before the switch sample
    a1, a2 = float(old.proxy_state()[0]), float(np.asarray(old.a2)[0])
    lane.servo.gains = g.replace(K=2 * g.K, L=0.5 * g.L)
    s = lane.step(SWITCH * pr.dt)
    tau_old = float(old.step(s.p_d, s.p)[0])
    F = float(g.F)
    assert s.f[0] < -1.0  # in contact
    documented = g.K * (a1 - a2) / pr.dt + (-0.5 * g.L) * a1  # ΔK·∇a/T + ΔL·a
    return float(s.tau[0]), tau_old, F, documented, lane, pr


@pytest.mark.parametrize("variant", ["psmc2+aff", "psmc+aff"])
def test_bumpless_keeps_tau_at_the_switch(variant):
    tau, tau_old, F, _, _, _ = _switch("bumpless", variant)
    assert abs(tau - tau_old) <= 0.01 * F
    assert abs(tau_old) < F  # a real test: unsaturated there


def test_paper_mode_jumps_by_the_documented_amount():
    tau, tau_old, F, documented, _, _ = _switch("paper")
    assert abs(tau_old) < F and abs(tau) < F
    assert abs(tau - tau_old) > 0.25 * F
    assert abs((tau - tau_old) - documented) <= 0.15 * abs(documented)


def test_bumpless_then_runs_the_new_law():
    """After the switch sample, the bumpless servo is the paper's law with the new gains on
    the shifted state: a fresh paper-mode servo given that state steps identically."""
    _, _, _, _, lane, pr = _switch("bumpless")
    s = lane.servo
    twin = make_controller("psmc2+aff", s.gains, pr.dt, 1)
    for name in ("a1", "a2", "a3", "pd1", "pd2", "e1", "e2"):
        setattr(twin, name, np.array(getattr(s, name), dtype=float))
    rng = np.random.default_rng(0)
    for _ in range(50):
        pd, p = s.pd1 + rng.normal(0, 1e-4, 1), s.pd1 + rng.normal(0, 1e-4, 1)
        assert np.array_equal(s.step(pd, p), twin.step(pd, p))


def test_bumpless_respects_a_smaller_bound():
    """F lowered at the switch: τ is the old τ clipped to the new bound."""
    g = Gains()
    c = make_controller("psmc2+aff", g, retune="bumpless")
    ref = make_controller("psmc2+aff", g)
    for k in range(100):
        pd, p = [1e-4 * k], [0.0]
        c.step(pd, p)
        ref.step(pd, p)
    c.gains = g.replace(F=5.0)
    tau_old = float(ref.step([1e-2], [0.0])[0])
    assert abs(tau_old) > 5.0
    assert float(c.step([1e-2], [0.0])[0]) == pytest.approx(np.sign(tau_old) * 5.0, abs=1e-12)


def test_retune_mode_is_validated_and_read_from_presets():
    c = make_controller("psmc2+aff", Gains())
    with pytest.raises(GainError, match="retune = 'smooth'; allowed: paper, bumpless"):
        c.set_retune("smooth")
    text = preset_to_toml(load_preset("exp1-pole"))
    assert 'retune = "paper"' in text
    pr = parse_preset(text.replace('retune = "paper"', 'retune = "bumpless"'))
    assert pr.retune == "bumpless"
    assert build_lanes(pr, variants=["psmc2+aff"])[0].servo.retune == "bumpless"
    assert parse_preset(preset_to_toml(pr)) == pr
    with pytest.raises(PresetError, match="controller.retune"):
        parse_preset(text.replace('retune = "paper"', 'retune = "smooth"'))


@pytest.mark.filterwarnings("ignore::controllers.GainWarning")
def test_arm_lanes_apply_the_bumpless_rule_in_the_fused_kernel_too():
    """Exp. IV's circle on the UR5 (the app's lanes, compiled kernel): three identical lanes,
    one retuned bumpless, one retuned paper-style, one not at all; at the switch the
    bumpless lane's τ equals the untouched lane's, the paper lane's jumps."""
    pr = load_preset("exp4")
    lanes = [build_lanes(pr, variants=["psmc2+aff"])[0] for _ in range(3)]
    for lane in lanes:
        lane.reset()
    drive = scenario_driver(pr, lanes)
    lanes[0].servo.set_retune("bumpless")
    g = lanes[0].servo.gains
    new = g.replace(K=2 * np.asarray(g.K), L=0.5 * np.asarray(g.L))
    F = np.asarray(g.F)
    k_s = 2600
    for k in range(k_s + 30):
        t = k * pr.dt
        drive(t, k)
        if k == k_s:
            lanes[0].servo.gains = new
            lanes[1].servo.gains = new
        taus = [np.array(lane.step(t).tau, dtype=float) for lane in lanes]
        if k < k_s:
            assert np.array_equal(taus[0], taus[2])
        if k == k_s:
            assert np.all(np.abs(taus[0] - taus[2]) <= 0.01 * F), (taus[0], taus[2])
            assert np.max(np.abs(taus[1] - taus[2]) / F) > 0.05
    assert getattr(lanes[0].servo, "_bumpless_old", None) is None
    assert not np.array_equal(taus[0], taus[2])  # it runs the new gains afterwards


def test_simulation_switch_and_export():
    sim = Simulation(load_preset("exp1-pole"))
    assert sim.retune == "paper"
    sim.set_retune("bumpless")
    assert all(sl.lane.servo.retune == "bumpless" for sl in sim.lanes)
    assert sim.to_preset().retune == "bumpless"
    sim.set_variant("psmc+aff")
    assert sim.lanes[0].lane.servo.retune == "bumpless"
    with pytest.raises(SimInputError, match="retune 'on' is not one of paper, bumpless"):
        sim.set_retune("on")
    sim.set_retune("paper")
    assert sim.lanes[0].lane.servo.retune == "paper" and sim.to_preset().retune == "paper"


@pytest.mark.parametrize("variant", ["psmc2+aff", "psmc", "spid+aff"])
def test_scalar_path_retunes_like_the_array_path(variant):
    g = Gains()
    a = make_controller(variant, g, retune="bumpless")
    s = make_controller(variant, g, retune="bumpless")
    rng = np.random.default_rng(3)
    for k in range(600):
        if k in (200, 201, 400):  # two changes before one step, then one more
            new = g.replace(K=float(rng.uniform(1e4, 1e5)), L=float(rng.uniform(1e4, 1e5)),
                            F=float(rng.uniform(5, 30)))
            a.gains, s.gains = new, new
        pd, p = float(rng.normal(0, 2e-3)), float(rng.normal(0, 2e-3))
        assert float(a.step([pd], [p])[0]) == s.step_scalar(pd, p)


@pytest.mark.filterwarnings("ignore::controllers.GainWarning")
def test_task_space_lanes_apply_the_bumpless_rule_too():
    """The default UR5 with a task-space virtual object (compiled task kernel), the hand
    pulling 10 cm sideways and 5 cm up: as for the joint-space lanes."""
    import dataclasses

    pr = load_preset("default")
    pr = pr.replace(virtual_object=dataclasses.replace(pr.virtual_object, space="task"))
    lanes = [build_lanes(pr, variants=["psmc2+aff"])[0] for _ in range(3)]
    for lane in lanes:
        lane.reset()
    lanes[0].servo.set_retune("bumpless")
    g = lanes[0].servo.gains
    new = g.replace(K=2 * np.asarray(g.K), L=0.5 * np.asarray(g.L))
    F = np.asarray(g.F)
    homes = [lane.plant.tool_position().copy() for lane in lanes]
    k_s = 600
    for k in range(k_s + 20):
        for lane, home in zip(lanes, homes):
            lane.plant.hand_target = home + np.array([0.0, 0.1, 0.05])
        if k == k_s:
            lanes[0].servo.gains = new
            lanes[1].servo.gains = new
        taus = [np.array(lane.step(k * pr.dt).tau, dtype=float) for lane in lanes]
        if k < k_s:
            assert np.array_equal(taus[0], taus[2])
        if k == k_s:
            assert np.all(np.abs(taus[0] - taus[2]) <= 0.01 * F), (taus[0], taus[2])
            assert np.max(np.abs(taus[1] - taus[2]) / F) > 0.02
    assert not np.array_equal(taus[0], taus[2])
