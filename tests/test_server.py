"""The web app without a browser: the simulation headless, then the viser server.

Part 1 checks the harness itself against a bare viser server (a test helper that could
not fail would make every test below meaningless). Part 2 drives ``Simulation`` headless
with ``advance`` (loop semantics). Part 3 starts ``TunerApp`` on a free port, in process,
rerun off, and drives it through its GUI handles and through a websocket client that
sends what a browser tab sends (``FakeViserClient``).
"""

from __future__ import annotations

import time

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

    async def on_gizmo(e):  # a coroutine, as the app's: viser awaits it in message order
        phases.append((e.phase, tuple(np.round(e.target.position, 6))))

    gizmo.on_update(on_gizmo)
    server.on_client_connect(lambda c: connected.append(c.client_id))
    server.on_client_disconnect(lambda c: disconnected.append(c.client_id))

    client = FakeViserClient(port)
    wait_until(lambda: connected, 20, "the fake client to count as connected")
    client.set_gui(slider._impl.uuid, 7.0)
    wait_until(lambda: seen_values == [7.0], 20, "the slider callback")
    assert slider.value == 7.0
    client.drag("/hand", [(0.1, 0.0, 0.0), (0.2, -0.1, 0.3)], end=False)
    wait_until(lambda: len(phases) == 3, 20, "start + 2 updates")
    assert [p for p, _ in phases] == ["start", "update", "update"]
    assert [pos for _, pos in phases[1:]] == [(0.1, 0.0, 0.0), (0.2, -0.1, 0.3)]
    np.testing.assert_allclose(gizmo.position, (0.2, -0.1, 0.3))
    assert client.received_frames > 0  # the server streamed the scene to it
    # server -> client: notifications and file downloads are decoded
    uploads: list[tuple[str, bytes]] = []
    button = server.gui.add_upload_button("import")
    button.on_upload(lambda e: uploads.append((e.target.value.name, e.target.value.content)))
    text = ("x = 1\n" * 2000).encode()  # several parts
    client.upload(button._impl.uuid, "p.toml", text)
    wait_until(lambda: uploads, 20, "the upload callback")
    assert uploads == [("p.toml", text)]
    server.get_clients()[connected[0]].add_notification("Refused", "K = -1 is out of range")
    server.get_clients()[connected[0]].send_file_download("a.toml", text)
    wait_until(lambda: client.notifications() == [("Refused", "K = -1 is out of range")], 20,
               "the notification to reach the client")
    wait_until(lambda: client.downloads().get("a.toml") == text, 20, "the download")
    client.close()  # mid-drag, like closing the tab while dragging
    wait_until(lambda: disconnected == connected, 20, "the disconnect callback")
    wait_until(lambda: phases[-1][0] == "end", 20, "viser's synthesized drag end")


# =========================================================================== part 2: Simulation


def _lane_snap(sim, i: int = 0) -> dict:
    return sim.snapshot()["lanes"][i]


def _gains_dict(g) -> dict:
    return {k: np.array(v, dtype=float) for k, v in g.as_dict().items()}


def _joint_values(value, dof: int) -> np.ndarray:
    """A gain or virtual-object value (scalar or per joint) as one value per joint."""
    return np.broadcast_to(np.asarray(value, dtype=float), (dof,)).copy()


def _assert_same_gains(a, b) -> None:
    da, db = _gains_dict(a), _gains_dict(b)
    assert da.keys() == db.keys()
    for k in da:
        np.testing.assert_array_equal(da[k], db[k], err_msg=f"gain {k}")


@pytest.fixture
def sim():
    from app.sim import Simulation

    s = Simulation()  # default preset: UR5, joint space, PSMC2+AFF
    yield s
    s.stop()


@pytest.fixture(scope="module")
def shared_sim():
    """One Simulation for the refusal tests: a refused value changes nothing, so they can
    share it (a wrongly accepted one fails its own test first)."""
    from app.sim import Simulation

    s = Simulation()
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
    for _ in range(100):  # 1 s (the default preset's hand is a light grip)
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
    assert np.all(_joint_values(g.F, sim.dof) == 2.0)
    assert np.all(_joint_values(sim.gains.F, sim.dof) == 2.0)
    for sl in sim.lanes:
        assert np.all(_joint_values(sl.lane.servo.gains.F, sim.dof) == 2.0)
    sim.single_step(1)
    tau = _lane_snap(sim)["tau"]
    assert np.abs(tau).max() <= 2.0 + 1e-12
    assert np.isclose(np.abs(tau).max(), 2.0)  # still saturated, at the new bound
    # per joint: only that joint's value changes
    K_before = _joint_values(sim.gains.K, sim.dof)
    g = sim.set_gains(joint=2, K=1234.0)
    K = _joint_values(g.K, sim.dof)
    assert K[2] == 1234.0
    np.testing.assert_array_equal(np.delete(K, 2), np.delete(K_before, 2))
    np.testing.assert_array_equal(_joint_values(sim.lanes[0].lane.servo.gains.K, sim.dof), K)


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
    _assert_same_gains(sim.gains, before)
    _assert_same_gains(sim.lanes[0].lane.servo.gains, before)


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
    np.testing.assert_array_equal(_joint_values(sim.lanes[0].lane.admittance.m, sim.dof),
                                  _joint_values(vo.m, sim.dof))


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


# =========================================================================== part 3: the app


PAPER_GAINS = dict(K=6e4, B=1e3, L=9e4, M=10.0, H=0.4, J=0.04, F=20.0)  # Sec. VI, 1-DOF
TABLE_I_MAX = dict(K=1e5, B=600.0, L=3e4, M=8.0, H=0.2, J=0.04, F=25.0)  # Table I, arm
TABLE_I_MIN_F = 7.0
#: SI units of each gain: translational (1-DOF) and rotational (joint space) reading.
UNITS = dict(K=("N/m", "N·m/rad"), B=("N·s/m", "N·m·s/rad"), L=("N/(m·s)", "N·m/(rad·s)"),
             M=("kg", "kg·m²"), H=("s",), J=("s²",), F=("N", "N·m"))


class Tuner:
    """A TunerApp on a free port (rerun off), its Simulation stepped by the test."""

    def __init__(self, preset=None) -> None:
        from app.server.app import TunerApp
        from app.sim import Simulation

        self.port = free_port()
        self.server = viser.ViserServer(host="127.0.0.1", port=self.port, verbose=False)
        self.sim = Simulation(preset)
        self.app = TunerApp(self.server, self.sim)  # with its 30 Hz display thread
        self.clients: list[FakeViserClient] = []

    def client(self) -> FakeViserClient:
        c = FakeViserClient(self.port)
        self.clients.append(c)
        wait_until(lambda: len(self.server.get_clients()) >= len(self.clients), 20,
                   "the tab to connect")
        return c

    def close(self) -> None:
        for c in self.clients:
            c.close()
        self.app.close()
        self.sim.stop()
        self.server.stop()


@pytest.fixture
def tuner():
    t = Tuner()
    yield t
    t.close()


def _uuid(handle) -> str:
    return handle._impl.uuid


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
        assert s.value == pytest.approx(_joint_values(getattr(sim.gains, name), sim.dof).max())
    assert app.sliders["F"].min <= TABLE_I_MIN_F


def test_app_slider_changes_gain_from_the_next_step(tuner):
    """Moving the F slider bounds |tau| from the next sample; with a joint selected the K
    slider edits only that joint."""
    app, sim = tuner.app, tuner.sim
    sim.hand_displacement = [0.05, 0.0, 0.0]
    sim.advance(0.05)
    assert np.abs(_lane_snap(sim)["tau"]).max() > 3.0
    F_before = _joint_values(sim.gains.F, sim.dof)
    app.sliders["F"].value = 3.0  # "all joints": every joint scaled, the largest to 3
    F_new = F_before * (3.0 / F_before.max())
    np.testing.assert_allclose(_joint_values(sim.gains.F, sim.dof), F_new, rtol=1e-15)
    np.testing.assert_allclose(_joint_values(sim.lanes[0].lane.servo.gains.F, sim.dof), F_new,
                               rtol=1e-15)
    sim.single_step(1)
    tau = _lane_snap(sim)["tau"]
    assert np.all(np.abs(tau) <= F_new * (1 + 1e-12))
    assert np.any(np.isclose(np.abs(tau), F_new, rtol=1e-12))  # the new bounds act at once
    options = app.joint_dropdown.options
    assert len(options) == 1 + sim.dof  # "all joints" + one per joint
    K_before = _joint_values(sim.gains.K, sim.dof)
    app.joint_dropdown.value = options[3]  # third joint
    assert app.sliders["K"].value == pytest.approx(K_before[2])  # shows that joint's value
    app.sliders["K"].value = 4321.0
    K = _joint_values(sim.gains.K, sim.dof)
    assert K[2] == 4321.0
    np.testing.assert_array_equal(np.delete(K, 2), np.delete(K_before, 2))
    np.testing.assert_array_equal(_joint_values(sim.lanes[0].lane.servo.gains.K, sim.dof), K)


def test_app_tab_edits_apply_refusals_notify_and_other_tabs_follow(tuner):
    """A slider edit from one tab reaches the simulation and is pushed to a second tab; an
    out-of-range number is refused with a one-line notification naming the field, the
    gain stays, and the slider snaps back."""
    sim, app = tuner.sim, tuner.app
    tab_a, tab_b = tuner.client(), tuner.client()
    k = _uuid(app.sliders["K"])
    tab_a.set_gui(k, 12300.0)
    wait_until(lambda: _joint_values(sim.gains.K, sim.dof).max() == 12300.0, 20,
               "K from the tab")
    wait_until(lambda: 12300.0 in tab_b.gui_values(k), 20, "the other tab to see K")
    for name, bad in (("K", -5.0), ("F", 0.0), ("B", -1.0), ("K", 1e9), ("J", 5.0)):
        before = sim.gains
        n = len(tab_a.notifications())
        tab_a.set_gui(_uuid(app.sliders[name]), bad)
        wait_until(lambda: len(tab_a.notifications()) > n, 20, f"the refusal of {name}={bad}")
        title, body = tab_a.notifications()[-1]
        assert name in body and "\n" not in body, (title, body)
        _assert_same_gains(sim.gains, before)
        shown = float(np.clip(_joint_values(getattr(sim.gains, name), sim.dof).max(),
                              app.sliders[name].min, app.sliders[name].max))
        wait_until(lambda: app.sliders[name].value == shown, 20,
                   f"the {name} slider to snap back to {shown}")
    assert _joint_values(sim.gains.K, sim.dof).max() == 12300.0
    # number inputs too: virtual mass must be > 0
    m_before = np.array(sim.virtual_object.m, dtype=float)
    n = len(tab_a.notifications())
    tab_a.set_gui(_uuid(app.vo_numbers["m"]), 0.0)
    wait_until(lambda: len(tab_a.notifications()) > n, 20, "the refusal of m = 0")
    assert "m" in tab_a.notifications()[-1][1]
    np.testing.assert_array_equal(sim.virtual_object.m, m_before)


def test_app_dragging_the_handle_moves_the_arm_and_a_dropped_tab_releases_it(tuner):
    """A drag of the hand handle from a tab puts the hand target there; the hand force
    appears and the arm follows; when the tab disconnects mid-drag the hand lets go."""
    sim, app = tuner.sim, tuner.app
    tab = tuner.client()
    home = app._home_world()
    np.testing.assert_allclose(app.handle.position, home, atol=1e-3)  # handle at the tool
    d = np.array([0.05, 0.0, 0.0])
    tab.drag("/hand", [home + d / 2, home + d], end=False)
    wait_until(lambda: sim.hand_displacement is not None
               and np.allclose(sim.hand_displacement, d, atol=1e-9), 20, "the hand target")
    tool0 = _lane_snap(sim)["tool"].copy()
    sim.advance(0.05)
    assert np.linalg.norm(_lane_snap(sim)["f_hand"]) > 1.0
    sim.advance(0.95)  # the default preset's hand is a light grip
    snap = _lane_snap(sim)
    assert (snap["tool"] - tool0) @ d / np.linalg.norm(d) > 0.02
    tab.close()  # the tab goes away while still dragging
    wait_until(lambda: sim.hand_displacement is None, 20, "the hand to be released")
    sim.single_step(1)
    np.testing.assert_array_equal(_lane_snap(sim)["f_hand"], 0.0)
    assert _lane_snap(sim)["hand_target"] is None


def test_app_drag_end_releases_unless_hold(tuner):
    sim, app = tuner.sim, tuner.app
    tab = tuner.client()
    home = app._home_world()
    tab.drag("/hand", [home + [0.0, 0.03, 0.0]], end=True)
    wait_until(lambda: sim.hand_displacement is None and app._drag_client is None, 20,
               "release at drag end")
    app.hold_checkbox.value = True
    tab.drag("/hand", [home + [0.0, 0.03, 0.0]], end=True)
    wait_until(lambda: app._drag_client is None and sim.hand_displacement is not None, 20,
               "the drag to end")
    np.testing.assert_allclose(sim.hand_displacement, [0.0, 0.03, 0.0], atol=1e-9)
    app.release_button.value = True  # "release hand"
    assert sim.hand_displacement is None


BAD_FILES = {
    "broken.toml": b"[controller\nK = 1.0\n",                         # not TOML
    "unknown.toml": b"[controller]\nKK = 1.0\n",                      # unknown key
    "range.toml": b"[controller]\nK = -1.0\n",                        # out of range
    "zero_f.toml": b"[controller]\nF = 0.0\n",                        # F must be > 0
    "type.toml": b"[virtual_object]\nm = \"heavy\"\n",                # wrong type
    "variant.toml": b"[controller]\nvariant = \"pid\"\n",             # unknown scheme
    "binary.toml": bytes(range(256)),                                  # not text
}


def test_app_bad_import_is_refused_and_changes_nothing(tuner):
    from app.io.presets import preset_to_toml

    sim, app = tuner.sim, tuner.app
    app.sliders["K"].value = 23400.0  # a non-default state to protect
    tab = tuner.client()
    before = preset_to_toml(sim.to_preset())
    lanes_before = list(sim.lanes)
    for name, content in BAD_FILES.items():
        n = len(tab.notifications())
        tab.upload(_uuid(app.import_button), name, content)
        wait_until(lambda: len(tab.notifications()) > n, 20, f"the refusal of {name}")
        title, body = tab.notifications()[-1]
        assert title == "Refused" and name in body and "\n" not in body, (name, title, body)
        assert preset_to_toml(sim.to_preset()) == before, f"{name} changed the state"
        assert sim.lanes == lanes_before, f"{name} rebuilt the lanes"
    assert _joint_values(sim.gains.K, sim.dof).max() == 23400.0


def test_app_export_then_import_restores_the_state(tuner):
    """Export (download to the tab) -> change things -> import the file: same state."""
    from app.io.presets import parse_preset, preset_to_toml

    sim, app = tuner.sim, tuner.app
    app.sliders["K"].value = 45600.0
    app.sliders["F"].value = 12.5
    app.vo_numbers["m"].value = 2.5
    app.hand_numbers["stiffness"].value = 800.0
    app.variant_dropdown.value = "PSMC+AFF"
    assert sim.variant == "psmc+aff"
    tab = tuner.client()
    tab.click(_uuid(app.export_button))
    files = wait_until(lambda: tab.downloads(), 20, "the export download")
    (fname, text), = files.items()
    assert fname.endswith(".toml")
    exported = text.decode()
    assert preset_to_toml(parse_preset(exported)) == exported  # normalized already
    assert preset_to_toml(sim.to_preset()) == exported
    app.sliders["K"].value = 1000.0
    app.vo_numbers["m"].value = 7.0
    app.variant_dropdown.value = "SPID"
    assert preset_to_toml(sim.to_preset()) != exported
    n = len(tab.notifications())
    tab.upload(_uuid(app.import_button), fname, text)
    wait_until(lambda: len(tab.notifications()) > n, 20, "the import")
    assert tab.notifications()[-1][0] == "Imported", tab.notifications()[-1]
    assert preset_to_toml(sim.to_preset()) == exported
    assert _joint_values(sim.gains.K, sim.dof).max() == 45600.0
    assert _joint_values(sim.gains.F, sim.dof).max() == 12.5
    assert sim.variant == "psmc+aff" and sim.lanes[0].variant == "psmc+aff"
    assert app.sliders["K"].value == 45600.0  # the panel shows the imported state


def test_app_drag_is_not_undone_by_the_drawing_thread(tuner):
    """A drag's first update must reach the sim at the hand's position, even while the
    drawing thread keeps placing the released gizmo on the tool. viser stores the tab's
    position in the handle before it calls back; a callback run later in its thread pool
    could read the tool's position instead (seen in CI: the hand target at the home tool
    point, d = 0). Several grabs, each checked as soon as the sim has a hand target."""
    import threading

    sim, app = tuner.sim, tuner.app
    stop = threading.Event()

    def place_forever():  # the drawing thread at far more than 30 Hz
        while not stop.is_set():
            app._place_handle(sim.snapshot())

    placer = threading.Thread(target=place_forever, daemon=True)
    placer.start()
    tab = tuner.client()
    try:
        for k in range(12):
            d = np.array([0.0, 0.01 * (k + 1), 0.005 * (k % 3)])
            tab.drag("/hand", [app._home_world() + d], end=False)
            wait_until(lambda: sim.hand_displacement is not None, 20, "the hand target")
            got = sim.hand_displacement
            np.testing.assert_allclose(got, d, atol=1e-9, err_msg=f"grab {k}")
            np.testing.assert_allclose(sim.lanes[0].plant.hand_target - sim.lanes[0].home_tool,
                                       d, atol=1e-9, err_msg=f"grab {k}")
            tab.drag("/hand", [], end=True)  # let go: the hand is released
            wait_until(lambda: sim.hand_displacement is None, 20, "the release")
    finally:
        stop.set()
        placer.join(5)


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
        np.testing.assert_array_equal(_joint_values(sl.lane.servo.gains.F, sim.dof),
                                      _joint_values(sim.gains.F, sim.dof))
        assert _joint_values(sl.lane.servo.gains.F, sim.dof).max() == 17.5
    tab = tuner.client()
    d = np.array([0.0, 0.04, 0.0])
    tab.drag("/hand", [app._home_world() + d], end=False)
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
    late.set_gui(_uuid(app.sliders["K"]), 33300.0)
    wait_until(lambda: _joint_values(sim.gains.K, sim.dof).max() == 33300.0, 20,
               "an edit after divergence")
    late.click(_uuid(app.lane_reset_buttons[1]))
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
        targets.append(_lane_snap(sim)["hand_target"].copy())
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
    active = _lane_snap(sim)["active_joints"]
    assert list(active) == [0]
    assert abs(q[0] - q0[0]) > 1e-3
    np.testing.assert_allclose(q[1:], q0[1:], atol=1e-12)
    app.sliders["K"].value = 5000.0
    assert np.all(_joint_values(sim.gains.K, sim.dof) == 5000.0)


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
            dist.append(float(n @ (_lane_snap(sim)["tool"] - p0)))
            fn.append(float(n @ sim.lanes[0].plant.f_env))
        return min(dist), min(fn)

    d_wall, f_wall = push()
    assert d_wall > -0.05, f"the tool went {-d_wall:.3f} m into the wall"
    assert f_wall < -50.0, f"contact force along the normal only {f_wall:.1f} N"
    app.env_dropdown.value = "none"
    assert sim.environment["kind"] == "none"
    d_free, f_free = push()
    assert d_free < -0.08 and f_free == 0.0, (d_free, f_free)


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
    from app.sim import SimEvent

    sim.events.put(SimEvent("diverged", "lane X diverged (test)", "X"))
    wait_until(lambda: ("Lane diverged", "lane X diverged (test)") in app.messages, 10,
               "the event to become a notification")
    tuner.client()
    wait_until(lambda: len(frames) >= 3, 20, "frames once a tab is open")


def test_cli_serve_answers_and_a_bad_preset_is_one_line():
    """`python -m app serve --port P --rerun off` serves the page and streams the scene;
    `--preset` naming nothing exits 2 with a one-line message, no traceback."""
    import subprocess
    import sys
    import urllib.request

    try:
        from browser_util import REPO, ServerProcess
    except ImportError:
        from tests.browser_util import REPO, ServerProcess

    with ServerProcess() as srv:
        html = urllib.request.urlopen(srv.url, timeout=10).read().decode()
        assert "<html" in html.lower()
        tab = FakeViserClient(srv.port)
        wait_until(lambda: tab.received_bytes > 100_000, 30,
                   "the arm meshes to stream", on_fail=srv.log_text)
        tab.close()
        wait_until(lambda: f"http://127.0.0.1:{srv.port}/" in srv.log_text(), 20,
                   "the URL to be printed", on_fail=srv.log_text)
    out = subprocess.run([sys.executable, "-m", "app", "serve", "--port", str(free_port()),
                          "--rerun", "off", "--preset", "no-such-preset"], cwd=REPO,
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 2, out
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and "no-such-preset" in lines[0], out.stderr
    assert "Traceback" not in out.stderr


def test_missed_samples_count_the_current_run_only(shared_sim):
    """Samples dropped while an old run could not keep up (e.g. while new lanes were being
    built for a compare switch) are not charged to the run that a reset starts."""
    sim = shared_sim
    sim.missed_steps = 1234
    sim.reset()
    assert sim.missed_steps == 0 and sim.t == 0.0


def test_rerun_that_cannot_start_says_why_in_the_panel(monkeypatch):
    """`serve --rerun spawn` where no window can open: the panel's rerun line says rerun is not
    running and why, and the page, the scene and the simulation work as without rerun."""
    import urllib.request

    from app.server.app import serve

    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    port = free_port()
    app = serve(host="127.0.0.1", port=port, rerun="spawn", block=False)
    try:
        line = app.rerun_link.content
        assert line.startswith("**rerun**: not running") and "no display" in line, line
        assert app.sim.live is None
        html = urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=10).read().decode()
        assert "<html" in html.lower()
        tab = FakeViserClient(port)
        wait_until(lambda: tab.received_bytes > 100_000, 30, "the arm meshes to stream")
        tab.close()
        t0 = app.sim.t
        wait_until(lambda: app.sim.t > t0 + 0.05, 30, "the simulation to advance")
    finally:
        app.close()
        app.sim.stop()
        app.server.stop()


def test_rerun_that_stops_while_serving_says_why_in_the_panel():
    """A stream that fails later (a viewer process killed, a full disk) is dropped by the
    simulation, and the display loop turns the panel's link into the reason."""

    class FailingStream:
        mode, viewer_url, path = "serve", "http://127.0.0.1:9/?url=x", None

        def log_block(self, lane_name, t, signals):
            raise RuntimeError("the gRPC server is gone")

        def reset_blueprint(self, lanes, joint_names=None, dof=None):
            pass

    tuner = Tuner()
    try:
        tuner.sim.live = FailingStream()
        tuner.app.sync_rerun_line()
        assert "open the viewer" in tuner.app.rerun_link.content
        tuner.sim.advance(0.5)
        assert tuner.sim.live is None
        wait_until(lambda: "not running" in tuner.app.rerun_link.content, 20,
                   "the rerun line to change")
        assert "the gRPC server is gone" in tuner.app.rerun_link.content
    finally:
        tuner.close()


def test_app_export_formats_and_the_bumpless_checkbox(tuner):
    """The Export's format choice downloads that format (it loads back to the same state);
    the bumpless-retune checkbox switches every lane's servo and is exported."""
    from app.io.export import parse_json, parse_yaml
    from app.io.presets import preset_to_toml

    sim, app = tuner.sim, tuner.app
    app.retune_checkbox.value = True
    assert sim.retune == "bumpless" and sim.lanes[0].lane.servo.retune == "bumpless"
    tab = tuner.client()
    for fmt, suffix, reader in (("yaml", ".yaml", parse_yaml), ("json", ".json", parse_json)):
        app.export_format.value = fmt
        tab.click(_uuid(app.export_button))
        files = wait_until(lambda: {k: v for k, v in tab.downloads().items()
                                    if k.endswith(suffix)}, 20, f"the {fmt} download")
        (fname, text), = files.items()
        back = reader(text)
        assert back.retune == "bumpless"
        assert preset_to_toml(back) == preset_to_toml(sim.to_preset())
    app.export_format.value = "c"
    tab.click(_uuid(app.export_button))
    files = wait_until(lambda: {k: v for k, v in tab.downloads().items() if k.endswith(".h")},
                       20, "the C download")
    (_, text), = files.items()
    assert b"PSMC2_PRESET_RETUNE PSMC2_RETUNE_BUMPLESS" in text
    app.retune_checkbox.value = False
    assert sim.retune == "paper"


def test_app_imports_a_yaml_export(tuner):
    from app.io.export import export_text
    from app.io.presets import load_preset

    sim, app = tuner.sim, tuner.app
    text = export_text(load_preset("exp4"), "yaml")
    tab = tuner.client()
    n = len(tab.notifications())
    tab.upload(_uuid(app.import_button), "exp4.yaml", text.encode())
    wait_until(lambda: len(tab.notifications()) > n, 20, "the import")
    assert tab.notifications()[-1][0] == "Imported", tab.notifications()[-1]
    assert sim.preset.name == "exp4"
    assert sim.to_preset().gains == load_preset("exp4").gains
    assert np.array_equal(sim.to_preset().virtual_object.m, load_preset("exp4").virtual_object.m)
