"""Bumpless retune (controllers/retune.py): K ×2 and L ×0.5 mid-contact in Exp. I.

With ``retune = "bumpless"`` τ at the switch equals what the old gains would have output at
that sample (a copy of the servo, old gains, same inputs); with the paper's law it jumps by
about ΔK·∇a/T + ΔL·a, as PSMC2's docstring says.
"""

from __future__ import annotations

import copy

import numpy as np
import pytest

from app.io.presets import PresetError, build_lanes, load_preset, parse_preset, preset_to_toml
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
