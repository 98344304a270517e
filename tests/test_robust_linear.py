"""The linear view (issue 14, part 4): the unsaturated (36) is the sampled PID + AFF whose
transfer functions app.robust.linear builds; the sampled plant is the exact zero-order-hold
one; the gain margin is where the closed loop turns unstable; robust --linear reports it."""

from __future__ import annotations

import json
import math

import control
import numpy as np
import pytest

from app.io.presets import load_preset
from app.robust import linear
from app.robust.cli import main as robust_main
from controllers import Gains, make_controller

T = 1e-3


@pytest.mark.parametrize("variant", ["psmc2+aff", "psmc+aff", "spid+aff"])
def test_unsaturated_servo_is_the_pid_with_aff_transfer_functions(variant):
    g = Gains(K=60000.0, B=1000.0, L=90000.0, M=10.0, H=0.4, J=0.04, F=1e9)
    servo = make_controller(variant, g, T, 1)
    servo.reset([0.0], [0.0])
    rng = np.random.default_rng(1)
    n = 300
    pd = np.cumsum(rng.normal(0.0, 1e-4, n))
    p = np.cumsum(rng.normal(0.0, 1e-4, n))
    tau = np.array([float(np.ravel(servo.step([pd[k]], [p[k]]))[0]) for k in range(n)])
    t = np.arange(n) * T
    C = linear.pid_z(g.K, g.B, g.L, T)
    F = linear.aff_z(g.M, T)
    ref = (control.forced_response(C, t, pd - p).outputs
           + control.forced_response(F, t, pd).outputs)
    assert np.max(np.abs(tau - ref)) <= 1e-9 * np.max(np.abs(tau))


def test_sampled_plant_is_the_exact_zero_order_hold():
    mass, c = 10.0, 5.0
    P = linear.plant_z(mass, c, T)
    t = np.arange(4) * T
    y = control.forced_response(P, t, np.ones(4)).outputs
    for k in range(1, 4):  # constant force 1 N from rest: p(t) = t/c - m/c² (1 - e^{-ct/m})
        tk = k * T
        exact = tk / c - mass / c ** 2 * (1.0 - math.exp(-c * tk / mass))
        assert y[k] == pytest.approx(exact, rel=1e-9)


def test_gain_margin_is_where_the_closed_loop_turns_unstable():
    p = load_preset("exp1-pole")
    loop = linear.loops(p, "psmc2+aff")["contact"]
    m = linear.margins(loop)
    assert m["stable"] and math.isfinite(m["gm_db"]) and m["gm_db"] > 0
    k = 10 ** (m["gm_db"] / 20)

    def stable(gain):
        return bool(np.all(np.abs(control.poles(control.feedback(gain * loop, 1))) < 1))

    assert stable(k * 0.97) and not stable(k * 1.03)


def test_robust_linear_section(tmp_path, capsys):
    rc = robust_main(["--preset", "exp1-pole", "--vary", "mass:6:10", "--samples", "4",
                      "--variant", "psmc2+aff,psmc+aff,spid", "--duration", "1",
                      "--linear", "--no-progress", "--out", str(tmp_path)])
    assert rc == 0
    assert "linear:" in capsys.readouterr().out
    data = json.loads((tmp_path / "robust.json").read_text())
    a, b, c = (data["results"][v]["linear"] for v in ("psmc2+aff", "psmc+aff", "spid"))
    assert a == b  # same effective K, B, L, M: the same linear loops
    assert a["metrics"]["servo_pm_deg"] == c["metrics"]["servo_pm_deg"]  # M is feedforward
    assert a["metrics"]["contact_pm_deg"] != c["metrics"]["contact_pm_deg"]  # not in contact
    nominal = linear.flat(linear.linear_view(load_preset("exp1-pole"), "psmc2+aff"))
    assert a["nominal"] == pytest.approx(nominal)
    assert c["fraction_stable"] == 0.0  # SPID without AFF: the linear contact loop is unstable
