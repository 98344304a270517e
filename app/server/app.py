"""The viser web app: scene + panel around a :class:`~app.sim.Simulation`.

``serve()`` is what ``psmc-tuner serve`` runs. :class:`TunerApp` builds the scene
(:mod:`app.server.scene`) and the panel (:mod:`app.server.panel`) on a
``viser.ViserServer``, and runs one display thread at ~30 Hz that draws the simulation's
snapshot, refreshes readouts and plots, and turns simulation events (a diverged lane) into
notifications. The simulation thread itself is the Simulation's; this module holds no
control logic (docs/design.md: a thin UI).
"""

from __future__ import annotations

import collections
import logging
import secrets
import signal
import socket
import sys
import threading
import time
import traceback
from typing import Any

import numpy as np

# modules, not names: the tests patch warm.warm_all, bind.is_loopback and traces.LiveStream
from app import traces
from app.io.presets import Preset, for_robot, load_preset
from app.run import warm
from app.server import bind
from app.server.guard import MAX_MESSAGE_BYTES, ClientGuard
from app.server.panel import PanelMixin
from app.server.panel_ranges import PLOT_SIGNALS, PLOT_WINDOW
from app.server.scene import ArmsView, LaneView, MarksView, add_environment
from app.sim import Simulation, default_preset
from app.traces.common import parse_rerun_mode
from controllers import LABELS
from plants.robots import is_robot_file, robot_info, set_package_paths

log = logging.getLogger(__name__)

#: Display refresh of the scene [Hz]; readouts and plots refresh at READOUT_HZ.
SCENE_HZ = 30.0
READOUT_HZ = 4.0
#: How often the display thread looks for a tab (and for events) while none is open [s].
IDLE_PERIOD = 0.2
#: Length of the hand gizmo's arrows on screen [px], in every mode and at any camera distance.
GIZMO_PIXELS = 110.0


class TunerApp(PanelMixin):
    """The web app on ``server`` driving ``sim``.

    Handles kept for tests: ``sliders["K"]`` … ``sliders["F"]``, ``variant_dropdown``,
    ``compare_checkbox``, ``mode_dropdown``, ``joint_dropdown``, ``vo_numbers``,
    ``hand_numbers``, ``env_dropdown``, ``scenario_dropdown``, ``scenario_button``,
    ``play_button``, ``pause_button``, ``step_button``, ``reset_button``, ``speed_dropdown``,
    ``preset_dropdown``, ``load_button``, ``export_button``, ``import_button``, ``handle``
    (the hand's transform controls), ``plots``, ``readout``; ``messages`` lists every
    notification sent (title, body).
    """

    def __init__(self, server, sim: Simulation, start_thread: bool = True,
                 token: str | None = None) -> None:
        self.server, self.sim = server, sim
        #: the last notifications sent (title, body), newest last; bounded, so that a client
        #: flooding refusals cannot grow the server
        self.messages: collections.deque[tuple[str, str]] = collections.deque(maxlen=1000)
        self.lane_notices: dict[str, list] = {}  # lane -> its "diverged" notifications
        self.last_export: str | None = None
        self._syncing = False  # widgets are being set from the simulation (PanelMixin.syncing)
        self._sync_depth = 0
        self._sync_lock = threading.Lock()
        self._lock = threading.RLock()
        self._drag_client: int | None = None
        self._handle_lock = threading.Lock()  # the drag state against the gizmo's placing
        self._stop = threading.Event()
        self._kick = threading.Event()  # wakes the idle display thread (a tab connected)
        self._views: list[LaneView] = []
        self._marks: MarksView | None = None
        self._arms: ArmsView | None = None
        self._env_nodes: list = []
        self._generation = -1
        self._env_key: Any = None
        server.scene.set_up_direction("+z")
        # Plain lights instead of the HDRI map: much cheaper in software WebGL (the test
        # browser, laptops without a GPU) and the arm's own colours read better.
        server.scene.configure_environment_map(hdri=None)
        server.scene.add_light_hemisphere(
            "/lights/sky", sky_color=(255, 255, 255), ground_color=(110, 110, 120), intensity=1.6
        )
        self._draw_ground()
        # fixed: the gizmo's size is in screen pixels (drei's PivotControls), so it stays
        # grabbable however far the camera pulls back (three arms side by side)
        self.handle = server.scene.add_transform_controls(
            "/hand", scale=GIZMO_PIXELS, fixed=True, disable_rotations=True, depth_test=False,
            line_width=3.0,
        )
        self.handle.on_update(self._on_handle)
        server.on_client_connect(self._on_connect)
        server.on_client_disconnect(self._on_disconnect)
        self.build_panel()
        # every client message is checked before viser's handlers (app/server/guard.py)
        self.guard = ClientGuard(self, server, token=token)
        self.refresh()
        self._thread = None
        if start_thread:
            self._thread = threading.Thread(
                target=self._display_loop, name="psmc-display", daemon=True
            )
            self._thread.start()

    # ------------------------------------------------------------------ notifications
    def notify(
        self,
        title: str,
        body: str,
        client=None,
        color: str | None = None,
        auto_close: float | None = 6.0,
    ) -> None:
        """Show a notification to ``client`` (or every connected tab); remember it.
        Returns the notifications' handles (one per tab reached)."""
        self.messages.append((title, body))
        targets = [client] if client is not None else list(self.server.get_clients().values())
        handles = []
        for c in targets:
            try:
                handles.append(
                    c.add_notification(title, body, color=color, auto_close_seconds=auto_close)
                )
            except Exception:  # noqa: BLE001 - a gone client must not break the others
                pass
        return handles

    # ------------------------------------------------------------------ clients
    def _on_connect(self, client) -> None:
        self._kick.set()
        try:
            self._place_camera([client])
        except Exception:  # noqa: BLE001
            log.debug("camera placement failed", exc_info=True)

    def _on_disconnect(self, client) -> None:
        # A tab closed mid-drag releases the hand (viser also synthesizes a drag end).
        if self._drag_client is not None and self._drag_client == client.client_id:
            self.release_hand()

    def _place_camera(self, clients=None) -> None:
        n = len(self.sim.lanes)
        if n > 1:
            pos, look = (3.5, -0.7, 1.85), (0.15, 0.0, 0.2)
        else:
            pos, look = (-0.45, -1.5, 1.0), (0.38, 0.02, 0.18)
        self.server.initial_camera.position = pos
        self.server.initial_camera.look_at = look
        for c in clients if clients is not None else self.server.get_clients().values():
            c.camera.position = pos
            c.camera.look_at = look

    # ------------------------------------------------------------------ the hand handle
    def home_world(self) -> np.ndarray:
        sl = self.sim.lanes[0]
        return sl.offset + sl.home_tool

    async def _on_handle(self, event) -> None:
        """The gizmo's drag callback.

        It is a coroutine on purpose: viser awaits it in the event loop, in the order the
        tab's messages arrived, right after it stored the message's position in the handle.
        A plain callback runs later in viser's thread pool, where a start, its updates and
        the end can run out of order, and the drawing thread can move the gizmo back to
        the tool in between (the update then reads the tool's position, not the hand's).
        Nothing here suspends, so the next message waits until this one is applied.
        """
        try:
            position = np.array(event.target.position, dtype=float)
            if self.sim.scenario.hand_motion != "none":
                if event.phase == "start":
                    self.notify(
                        "Scripted hand",
                        "the scenario moves the hand; press 'stop script' to drag it yourself",
                        client=event.client,
                    )
                return
            if event.phase == "end":
                with self._handle_lock:
                    self._drag_client = None
                if not self.hold_checkbox.value:
                    self.release_hand()
                return
            if event.phase == "start":  # grabbing alone does not move the target
                with self._handle_lock:  # the drawing thread stops placing the gizmo
                    self._drag_client = event.client_id
            elif event.client_id == self._drag_client:
                self.move_hand(position)
            # else: an update after the drag ended (the page throttles its updates, one can
            # arrive after the end) or from a tab that never grabbed: it would grab the arm
            # again after the release, so it is dropped
        except Exception as exc:  # noqa: BLE001
            log.error("hand callback failed:\n%s", traceback.format_exc())
            self.notify("Error", f"{type(exc).__name__}: {exc}", client=event.client, color="red")

    def move_hand(self, world_position) -> None:
        """Put the hand target at ``world_position`` [m] (in lane 1's scene frame); every
        lane gets the same displacement relative to its own home tool point."""
        self.sim.hand_displacement = np.asarray(world_position, float) - self.home_world()

    def release_hand(self) -> None:
        """Let go of the arm: hand force goes to zero."""
        with self._handle_lock:
            self._drag_client = None
        self.sim.hand_displacement = None

    # ------------------------------------------------------------------ drawing
    def refresh(self) -> None:
        """Rebuild the scene if the lanes changed, then draw the current snapshot."""
        with self._lock:
            snap = self.sim.snapshot()
            gen = getattr(self.sim, "generation", None)
            if gen != self._generation or len(self._views) != len(snap["lanes"]):
                self._rebuild_views(snap)
                self._generation = gen
            env_key = repr((sorted(self.sim.environment.items()), self.sim.ground))
            if env_key != self._env_key:
                self._draw_environment()
                self._draw_ground()
                self._env_key = env_key
            with self.server.atomic():
                if self._arms is not None:
                    self._arms.update(snap["lanes"])
                if self._marks is not None:
                    self._marks.update(snap["lanes"])
                self._place_handle(snap)
            return snap

    def _rebuild_views(self, snap) -> None:
        if self._arms is not None:
            self._arms.remove()
        for view in self._views:
            self.server.scene.remove_by_name(view.root)
        if self._marks is not None:
            self._marks.remove(self.server.scene)
        lanes = self.sim.lanes
        plant = lanes[0].plant
        self._arms = ArmsView(
            self.server.scene,
            plant.model,
            plant.visual_model,
            np.array([sl.offset for sl in lanes]),
        )
        self._views = [
            LaneView(self.server.scene, i, sl.name, sl.offset) for i, sl in enumerate(lanes)
        ]
        self._marks = MarksView(self.server.scene, np.array([sl.offset for sl in lanes]))
        self._env_key = None
        self._place_camera()
        self.sync_panel()

    def _draw_ground(self) -> None:
        """The grid is the floor: at the ground's height, shaded while the arm meets it,
        lines only while the contact is switched off."""
        on, height = self.sim.ground, self.sim.ground_height
        self.grid = self.server.scene.add_grid(
            "/grid", width=6.0, height=6.0, cell_size=0.25, position=(0.0, 0.0, height),
            plane_color=(225, 228, 232), plane_opacity=0.55 if on else 0.0,
        )

    def _draw_environment(self) -> None:
        for node in self._env_nodes:
            try:
                node.remove()
            except Exception:  # noqa: BLE001
                pass
        self._env_nodes = []
        for view, sl in zip(self._views, self.sim.lanes):
            env = getattr(sl.plant, "environment", None)
            self._env_nodes += add_environment(self.server.scene, view.root, env)

    def _place_handle(self, snap) -> None:
        lane = snap["lanes"][0]
        target = lane["hand_target"]
        world = lane["offset"] + (target if target is not None else lane["tool"])
        # checked and written under the drag lock: a drag that started after the check
        # cannot have its first position overwritten by this frame's
        with self._handle_lock:
            if self._drag_client is not None:
                return
            if np.all(np.isfinite(world)) and np.abs(self.handle.position - world).max() > 1e-4:
                self.handle.position = tuple(float(x) for x in world)

    def _display_loop(self) -> None:
        """Draw at :data:`SCENE_HZ` while a tab is open; with none it only turns simulation
        events into (recorded) notifications, a few times a second. A tab that connects
        gets the scene as it was drawn last and wakes the thread: the next frame, readouts
        and plots follow at once."""
        period = 1.0 / SCENE_HZ
        next_readout = 0.0
        seen: set[type] = set()
        while not self._stop.is_set():
            t0 = time.perf_counter()
            try:
                if not self.server.get_clients():
                    for ev in self.sim.drain_events():
                        self._notify_event(ev)
                    next_readout = 0.0  # the first tab gets readouts and plots at once
                    if self._kick.wait(IDLE_PERIOD):
                        self._kick.clear()
                    continue
                snap = self.refresh()
                for ev in self.sim.drain_events():
                    self._notify_event(ev)
                if t0 >= next_readout:
                    next_readout = t0 + 1.0 / READOUT_HZ
                    self.update_readouts(snap)
                    self.update_plots(self.sim.history(PLOT_WINDOW, PLOT_SIGNALS))
            except Exception as exc:  # noqa: BLE001 - drawing trouble must not stop the app
                if type(exc) not in seen:  # the traceback once, then one line a time
                    seen.add(type(exc))
                    log.error("display loop:\n%s", traceback.format_exc())
                else:
                    log.error("%s", f"display loop again: {type(exc).__name__}: {exc}"[:200])
                time.sleep(0.5)
            self._stop.wait(max(0.0, period - (time.perf_counter() - t0)))

    def _notify_event(self, ev) -> None:
        title = {"diverged": "Lane diverged", "warning": "Note",
                 "finished": "Scenario finished"}.get(ev.kind, "Simulation")
        color = {"diverged": "red", "error": "red", "warning": "yellow"}.get(ev.kind)
        sticky = ev.kind in ("diverged", "error")
        handles = self.notify(title, ev.message, color=color,
                              auto_close=None if sticky else 10.0)
        if ev.kind == "diverged" and ev.lane is not None:  # closed when the lane is reset
            self.lane_notices.setdefault(ev.lane, []).extend(handles)
        self.sync_rerun_line()  # rerun stopped, say: its line says why

    def close(self) -> None:
        """Stop the display thread (the server and the simulation are the caller's)."""
        self._stop.set()
        self._kick.set()
        self.guard.close()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        if getattr(self, "map_tab", None) is not None:
            self.map_tab.close()
        if getattr(self, "robust_tab", None) is not None:
            self.robust_tab.close()


# ---------------------------------------------------------------------------------- serve
def resolve_preset(preset=None, robot: str | None = None):
    """The preset to serve: a name, a path, a Preset, or None (the default), fitted to
    ``robot`` if given (:func:`app.io.presets.for_robot`)."""
    return for_robot(load_preset_arg(preset), robot)


def load_preset_arg(preset=None):
    """``--preset``'s value as a Preset: a name, a path, a Preset, or None (the default)."""
    if preset is None:
        return default_preset()
    if isinstance(preset, Preset):
        return preset
    return load_preset(preset)


def make_live(rerun: str, preset, host: str = "127.0.0.1", memory: str | None = None):
    """``(stream, error)``: the rerun stream for ``--rerun`` bound to ``host`` like viser, or
    ``(None, None)`` when off; a failure to start gives ``(None, why)`` and the app runs without
    rerun (the panel's rerun line shows why). ``memory``: ``--rerun-memory`` (None: the default).
    """
    if rerun in (None, "off"):
        return None, None

    kwargs = {} if memory is None else {"server_memory_limit": memory}
    if host not in ("127.0.0.1", "localhost", "::1"):
        kwargs.update(
            host=host, public_host=socket.gethostname() if host in ("0.0.0.0", "::", "") else host
        )
    try:
        return traces.LiveStream(rerun, lanes=[LABELS[preset.variant]], dof=1, **kwargs), None
    except ValueError:
        raise
    except Exception as exc:  # noqa: BLE001 - the app is useful without rerun
        print(f"psmc-tuner: rerun disabled: {exc}", file=sys.stderr)
        return None, f"could not start: {exc}"


def announce_robot(robot: str, package_paths=()) -> None:
    """Set the ``--package-path`` directories and load ``robot`` once; a robot file's
    defaults and missing meshes are printed here, once. A robot that cannot be loaded
    raises :class:`plants.robots.RobotError` (one line: the CLI exits with status 2)."""
    set_package_paths(package_paths)
    if not is_robot_file(robot):
        return
    info = robot_info(robot)
    print(f"psmc-tuner: robot {info.path} ({info.source.upper()})", flush=True)
    for note in info.notes:
        print(f"psmc-tuner:   {note}", flush=True)


def _exit_on_sigterm() -> None:
    """Let ``kill PID`` (SIGTERM) run the same clean shutdown as Ctrl-C."""
    def interrupt(signum, frame):
        raise KeyboardInterrupt

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, interrupt)


def serve(
    host: str = "127.0.0.1",
    port: int = 8080,
    preset=None,
    robot: str | None = None,
    rerun: str = "serve",
    block: bool = True,
    compare: bool = False,
    rerun_memory: str | None = None,
    package_paths=(),
    tool_frame: str | None = None,
    token: str | None = None,
):
    """Start the web app (``psmc-tuner serve``) and print its URL.

    Args:
        host: address to bind (localhost unless the user asks otherwise).
        port: viser port.
        preset: preset name, TOML path, ``Preset`` or None (the default preset: UR5,
            joint-space admittance, PSMC2+AFF).
        robot: the arm overriding the preset's: an example-robot-data name (ur5, ur10,
            panda), a URDF or an MJCF file (:mod:`plants.robots`).
        package_paths: ``--package-path`` directories for a URDF's meshes.
        tool_frame: ``--tool-frame`` (None: the preset's, else the robot's default).
        rerun: ``serve`` | ``spawn`` | ``save:FILE.rrd`` | ``off``.
        rerun_memory: history kept for late viewers (``--rerun-memory``, e.g. ``256MiB``);
            None: :data:`app.traces.common.DEFAULT_SERVER_MEMORY`.
        block: run until Ctrl-C (False: return the running ``TunerApp``).
        compare: start in compare mode (the preset's three lanes side by side).
        token: the access token a tab must enter before it may change anything (None:
            none when ``host`` is loopback, else a generated one, printed).

    Bad values (an address or port that cannot be bound, a save folder that does not
    exist, more rerun memory than RAM) raise a one-line ``ValueError`` before anything
    starts.
    """
    bind.check_bind(host, port)  # before the slow start: one line, no other port tried
    if rerun not in (None, "off"):
        mode = parse_rerun_mode(rerun)
        if mode.path is not None and not mode.path.parent.is_dir():  # none is created
            raise ValueError(f"--rerun: save path {str(mode.path)!r}: folder "
                             f"{str(mode.path.parent)!r} does not exist")
    if rerun_memory is not None:  # a bad value is refused before the slow start, rerun off or not
        rerun_memory = traces.parse_memory_limit(rerun_memory)
        bind.check_memory(rerun_memory)
    if token is not None and not (8 <= len(token) <= 256 and token.isprintable()):
        raise ValueError("--token must be 8 to 256 printable characters")
    if token is None and not bind.is_loopback(host):
        token = secrets.token_urlsafe(16)
    p = load_preset_arg(preset)
    announce_robot(robot or p.plant.get("robot", "ur5"), package_paths)  # before the slow start
    print(f"psmc-tuner: loading {p.name!r}...", flush=True)
    warm.warm_all(warm.APP_KERNELS, quiet=True)  # numba's cache; cold: says what it compiles
    live, live_error = make_live(rerun, p, host, rerun_memory)
    sim = Simulation(p, live=live, robot=robot, tool_frame=tool_frame)
    sim.live_error = live_error
    if compare:
        sim.set_compare(True)
    try:
        server = bind.start_viser(host, port, MAX_MESSAGE_BYTES)
    except ValueError:
        if live is not None:
            live.close()
        raise
    app = TunerApp(server, sim, token=token)
    sim.start()
    sim.play()
    shown = "127.0.0.1" if host in ("0.0.0.0", "") else host
    print(f"psmc-tuner: web app on http://{shown}:{server.get_port()}/", flush=True)
    if token is not None:
        print(f"psmc-tuner: access token {token} (a tab enters it in its 'access token' "
              "field before it may change anything)", flush=True)
    if live is not None and getattr(live, "viewer_url", None):
        print(f"psmc-tuner: rerun viewer on {live.viewer_url}", flush=True)
    if not block:
        return app
    _exit_on_sigterm()
    try:
        while True:
            time.sleep(3600)
    except KeyboardInterrupt:
        pass
    finally:
        app.close()
        sim.stop()
        server.stop()
        if live is not None:
            live.close()
    return 0
