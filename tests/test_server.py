"""The web app without a browser: the simulation headless, then the viser server.

Part 1 checks the harness itself against a bare viser server (a test helper that could
not fail would make every test below meaningless). Part 2 drives ``Simulation`` headless
with ``advance`` (loop semantics). Part 3 starts ``TunerApp`` on a free port, in process,
rerun off, and drives it through its GUI handles and through a websocket client that
sends what a browser tab sends (``FakeViserClient``).
"""

from __future__ import annotations

import numpy as np
import pytest
import viser

try:
    from browser_util import FakeViserClient, free_port, port_answers, wait_until
except ImportError:  # tests/ imported as a package
    from tests.browser_util import FakeViserClient, free_port, port_answers, wait_until


# =========================================================================== part 1: harness


@pytest.fixture
def bare_server():
    server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    yield server
    server.stop()


def test_harness_fake_client_is_seen_as_a_browser_tab(bare_server):
    """GUI edits, gizmo drags and a dropped connection from FakeViserClient reach the
    server's callbacks exactly as a browser's would."""
    server = bare_server
    port = server.get_port()
    assert port_answers("127.0.0.1", port)
    slider = server.gui.add_slider("K", min=0.0, max=10.0, step=1.0, initial_value=1.0)
    gizmo = server.scene.add_transform_controls("/hand", scale=0.2)
    seen_values: list[float] = []
    phases: list[tuple[str, tuple]] = []
    connected: list[int] = []
    disconnected: list[int] = []
    slider.on_update(lambda e: seen_values.append(e.target.value))
    gizmo.on_update(lambda e: phases.append((e.phase, tuple(np.round(e.target.position, 6)))))
    server.on_client_connect(lambda c: connected.append(c.client_id))
    server.on_client_disconnect(lambda c: disconnected.append(c.client_id))

    client = FakeViserClient(port)
    wait_until(lambda: connected, 10, "the fake client to count as connected")
    client.set_gui(slider._impl.uuid, 7.0)
    wait_until(lambda: seen_values == [7.0], 10, "the slider callback")
    assert slider.value == 7.0
    client.drag("/hand", [(0.1, 0.0, 0.0), (0.2, -0.1, 0.3)], end=False)
    wait_until(lambda: len(phases) == 3, 10, "start + 2 updates")
    assert [p for p, _ in phases] == ["start", "update", "update"]
    assert phases[-1][1] == (0.2, -0.1, 0.3)
    np.testing.assert_allclose(gizmo.position, (0.2, -0.1, 0.3))
    assert client.received_frames > 0  # the server streamed the scene to it
    # server -> client: notifications and file downloads are decoded
    uploads: list[tuple[str, bytes]] = []
    button = server.gui.add_upload_button("import")
    button.on_upload(lambda e: uploads.append((e.target.value.name, e.target.value.content)))
    text = ("x = 1\n" * 2000).encode()  # several parts
    client.upload(button._impl.uuid, "p.toml", text)
    wait_until(lambda: uploads, 10, "the upload callback")
    assert uploads == [("p.toml", text)]
    server.get_clients()[connected[0]].add_notification("Refused", "K = -1 is out of range")
    server.get_clients()[connected[0]].send_file_download("a.toml", text)
    wait_until(lambda: client.notifications() == [("Refused", "K = -1 is out of range")], 10,
               "the notification to reach the client")
    wait_until(lambda: client.downloads().get("a.toml") == text, 10, "the download")
    client.close()  # mid-drag, like closing the tab while dragging
    wait_until(lambda: disconnected == connected, 10, "the disconnect callback")
    wait_until(lambda: phases[-1][0] == "end", 10, "viser's synthesized drag end")


# =========================================================================== part 2: Simulation


def _lane_snap(sim, i: int = 0) -> dict:
    return sim.snapshot()["lanes"][i]


def _gains_dict(g) -> dict:
    return {k: np.array(v, dtype=float) for k, v in g.as_dict().items()}


def _assert_same_gains(a, b) -> None:
    da, db = _gains_dict(a), _gains_dict(b)
    assert da.keys() == db.keys()
    for k in da:
        np.testing.assert_array_equal(da[k], db[k], err_msg=f"gain {k}")


@pytest.fixture
def sim():
    from app.server.sim import Simulation

    s = Simulation()  # default preset: UR5, joint space, PSMC2+AFF
    yield s
    s.stop()


def test_sim_default_is_one_ur5_lane_at_rest(sim):
    """Default: one PSMC2+AFF lane, 6 servo coordinates; with nobody touching the arm
    (gravity compensated, no hand) it stays exactly where it started."""
    assert [sl.variant for sl in sim.lanes] == ["psmc2+aff"]
    assert sim.dof == 6 and sim.mode == "joint_space"
    q0 = _lane_snap(sim)["q"].copy()
    sim.advance(0.3)
    snap = _lane_snap(sim)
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
    snap = _lane_snap(sim)
    np.testing.assert_allclose(snap["hand_target"], home + d, atol=1e-12)
    k_h = sim.hand.get("stiffness", 1000.0)
    np.testing.assert_allclose(snap["f_hand"], -k_h * d, rtol=0.02, atol=0.5)
    along = []
    for _ in range(25):  # 0.25 s
        sim.advance(0.01)
        along.append(float((_lane_snap(sim)["tool"] - home) @ (d / np.linalg.norm(d))))
    assert max(along) > 0.5 * np.linalg.norm(d), f"tool moved only {max(along):.4f} m along d"
    sim.hand_displacement = None
    sim.single_step(1)
    snap = _lane_snap(sim)
    assert snap["hand_target"] is None
    np.testing.assert_array_equal(snap["f_hand"], 0.0)


def test_sim_gain_change_applies_from_the_next_step(sim):
    """While the hand drags the arm the servo saturates at F = 20; after set_gains(F=2) the
    very next sample already obeys |tau| <= 2, on every lane's servo."""
    sim.hand_displacement = [0.05, 0.0, 0.0]
    sim.advance(0.05)
    assert np.abs(_lane_snap(sim)["tau"]).max() > 2.0 + 1e-9
    g = sim.set_gains(F=2.0)
    assert float(g.F) == 2.0 and float(sim.gains.F) == 2.0
    for sl in sim.lanes:
        assert float(np.max(sl.lane.servo.gains.F)) == 2.0
    sim.single_step(1)
    tau = _lane_snap(sim)["tau"]
    assert np.abs(tau).max() <= 2.0 + 1e-12
    assert np.isclose(np.abs(tau).max(), 2.0)  # still saturated, at the new bound
    # per joint: only that joint's value changes
    g = sim.set_gains(joint=2, K=1234.0)
    K = np.broadcast_to(np.asarray(g.K, dtype=float), (sim.dof,))
    assert K[2] == 1234.0 and np.all(np.delete(K, 2) == 60000.0)
    np.testing.assert_array_equal(np.asarray(sim.lanes[0].lane.servo.gains.K), K)


@pytest.mark.parametrize("kwargs, field", [
    (dict(K=-1.0), "K"), (dict(F=0.0), "F"), (dict(B=float("nan")), "B"),
    (dict(Q=1.0), "Q"), (dict(joint=6, K=1.0), "joint"), (dict(L="abc"), "L"),
])
def test_sim_refuses_bad_gains_and_changes_nothing(sim, kwargs, field):
    before = sim.gains
    with pytest.raises(ValueError) as info:
        sim.set_gains(**kwargs)
    msg = str(info.value)
    assert field in msg and "\n" not in msg
    _assert_same_gains(sim.gains, before)
    _assert_same_gains(sim.lanes[0].lane.servo.gains, before)


def test_sim_refuses_bad_panel_values_and_changes_nothing(sim):
    """Virtual object, hand, speed, hand displacement, scenario, environment, mode and
    variant: each refusal is a one-line ValueError naming the field; state unchanged."""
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
    assert (sim.virtual_object.m, sim.virtual_object.b) == (vo.m, vo.b)
    assert sim.hand == hand and sim.environment == env and sim.speed == speed
    assert sim.scenario == scenario and sim.variant == variant
    assert sim.hand_displacement is None
    assert sim.lanes[0].lane.admittance.m == vo.m  # the live virtual object kept too
