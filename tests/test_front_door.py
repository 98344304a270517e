"""The front door: ``psmc_tuner`` re-exports the public API, and its names work end to end."""

from __future__ import annotations

import numpy as np
import pytest

import app.io.presets
import app.map.compute
import app.run.loop
import app.sim
import controllers
import psmc_tuner
from psmc_tuner import (
    VARIANTS,
    PsmcError,
    Simulation,
    build_lanes,
    compute_map,
    load_preset,
    make_controller,
    parse_axis,
    run,
)


def test_every_public_name_is_the_internal_object():
    """Re-exports, not copies: ``psmc_tuner.X is`` the object the internal modules use."""
    assert psmc_tuner.controllers is controllers
    assert psmc_tuner.Simulation is app.sim.Simulation
    assert psmc_tuner.load_preset is app.io.presets.load_preset
    assert psmc_tuner.run is app.run.loop.run
    assert psmc_tuner.compute_map is app.map.compute.compute_map
    assert psmc_tuner.Gains is controllers.Gains
    for name in psmc_tuner.__all__:
        assert getattr(psmc_tuner, name) is not None, name


def test_a_short_run_matches_the_laws_fed_its_own_inputs():
    """load_preset -> build_lanes -> run; a fresh servo from ``make_controller`` fed the trace's
    own p_d(k), p(k) gives the trace's τ(k) (36), and |τ| ≤ F throughout."""
    preset = load_preset("exp1-pole")
    variants = ("psmc2+aff", "spid+aff")
    traces = run(build_lanes(preset, variants), duration=0.3, dt=preset.dt)
    assert [t.name for t in traces] == ["PSMC2+AFF", "SPID+AFF"]
    F = float(np.max(preset.gains.F))
    for variant, tr in zip(variants, traces):
        assert tr.tau.shape == (300, 1)
        assert np.all(np.abs(tr.tau) <= F * (1 + 1e-12))
        servo = make_controller(variant, preset.gains, preset.dt, 1)
        servo.reset(tr.p[0], tr.p[0])  # the lane starts at rest on p(0)
        tau = np.array([servo.step(tr.p_d[k], tr.p[k]) for k in range(len(tr.t))])
        np.testing.assert_allclose(tau, tr.tau, rtol=1e-12, atol=1e-12 * F)
    assert np.max(np.abs(traces[0].tau)) > 0.1  # the run did something


def test_the_simulation_runs_headless():
    sim = Simulation(load_preset("default"))
    sim.advance(0.02)
    before = sim.snapshot()["lanes"][0]["tool"]
    sim.hand_displacement = np.array([0.0, 0.0, 0.05])
    sim.advance(0.2)
    snap = sim.snapshot()
    assert snap["t"] == pytest.approx(0.22)
    lane = snap["lanes"][0]
    assert lane["variant"] in VARIANTS
    assert not lane["diverged"]
    assert lane["tool"][2] > before[2]  # the hand pulls the tool up


def test_a_tiny_map():
    preset = load_preset("exp1-pole")
    x = parse_axis("K:3e4:6e4:2", preset=preset)
    y = parse_axis("L:4e4:9e4:2", preset=preset)
    result = compute_map(preset, x, y, ["psmc2+aff"], duration=0.1, executor="serial")
    assert result.labels["psmc2+aff"].shape == (2, 2)


def test_one_except_for_the_users_errors():
    with pytest.raises(PsmcError, match="no-such-preset"):
        load_preset("no-such-preset")
    with pytest.raises(PsmcError, match="NAME:LOW:HIGH:COUNT"):
        parse_axis("K:1")
