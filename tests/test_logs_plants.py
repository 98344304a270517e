"""What the log recorder needs from the plants (``set_coulomb``, for Stribeck friction) and
the closed-loop replay, each against an independent computation."""

from __future__ import annotations

import numpy as np

from app.io.presets import build_plant, load_preset
from app.logs import Log
from app.logs.record import free_space_preset
from app.logs.replay import replay
from controllers import Admittance, make_controller


def _run(plant, taus):
    out = []
    for tau in taus:
        plant.step(tau)
        out.append(np.array(plant.position(), float))
    return np.array(out)


def test_joint1dof_set_coulomb_is_a_plant_built_with_that_friction():
    preset = free_space_preset(load_preset("exp1-pole"))
    taus = 15.0 * np.sin(np.arange(400) * 0.03)
    a = build_plant(preset)
    a.reset(0.0)
    a.set_coulomb(4.0)
    b = build_plant(preset.replace(plant={**preset.plant, "coulomb": 4.0}))
    b.reset(0.0)
    np.testing.assert_array_equal(_run(a, taus), _run(b, taus))


def test_arm_set_coulomb_is_an_arm_built_with_that_friction():
    preset = free_space_preset(load_preset("default"))
    fc = [3.0, 2.0, 1.0, 0.5, 0.4, 0.3]
    taus = [6.0 * np.sin(0.02 * k + np.arange(6)) for k in range(200)]
    a = build_plant(preset)
    a.reset()
    a.set_coulomb(fc)
    b = build_plant(preset.replace(plant={**preset.plant, "coulomb": tuple(fc)}))
    b.reset()
    np.testing.assert_allclose(_run(a, taus), _run(b, taus), rtol=0, atol=1e-13)


def test_closed_loop_replay_is_the_preset_controller_on_the_logged_forces():
    """A log made by the loop written out here (virtual object (6), the servo, the plant
    pushed by the logged force) is what ``replay(..., "closed")`` reproduces."""
    preset = load_preset("exp1-pole")
    dt, n = preset.dt, 1500
    t = dt * np.arange(n)
    f = 3.0 * np.sin(2 * np.pi * 1.3 * t)  # the robot pushes on something that pushes back
    f_d = np.where(t < 0.7, -4.0, 2.0)
    plant = build_plant(free_space_preset(preset))
    plant.reset(0.0)
    servo = make_controller(preset.variant, preset.gains, dt, 1)
    adm = Admittance(preset.virtual_object.m, preset.virtual_object.b, dt, 1)
    servo.reset([0.0], [0.0])
    adm.reset([0.0])
    q, v, tau = (np.empty((n, 1)) for _ in range(3))
    for k in range(n):
        q[k], v[k] = plant.position_scalar(), plant.velocity_scalar()
        p_d = adm.step([f[k]], f_d[k])
        tau[k] = servo.step(p_d, q[k])
        plant.step_scalar(float(tau[k, 0]) - f[k])
    log = Log(t=t, q=q, v=v, tau=tau, f=f[:, None], f_d=f_d, position_unit="m")
    res = replay(log, preset, "closed")
    np.testing.assert_allclose(res.sim_q, q, atol=1e-12)
    np.testing.assert_allclose(res.sim_tau, tau, atol=1e-9)
    assert np.ptp(q) > 1e-3  # it moved
