"""The control panel: the play bar, one class per tab, the live plots and readouts.

Built by :class:`app.server.app.TunerApp` (a :class:`PanelMixin`). Every widget edits a
parameter of the Simulation, nothing else. The tabs are their own classes, each in its module:
:class:`~app.server.controller_tab.ControllerTab`, :class:`~app.server.hand_env_tab.HandEnvTab`,
:class:`~app.server.scenario_tab.ScenarioTab`, :class:`~app.server.presets_tab.PresetsTab`,
:class:`~app.server.map_tab.MapTab`, :class:`~app.server.robust_tab.RobustTab`,
:class:`~app.server.logs_tab.LogsTab`; their ranges, units and labels are
:mod:`app.server.panel_ranges`. Every callback is bound through :meth:`PanelMixin.bind`, which
wraps it: a refused value (``ValueError`` from the validators) shows its one-line message as a
notification to the tab that sent it and the widget snaps back to the value in force; any
other exception is reported the same way and never reaches viser's worker thread.
"""

from __future__ import annotations

import contextlib
import functools
import logging
import math
from typing import Any, Callable, Iterator

import numpy as np
import viser.uplot as up

from app.server.controller_tab import ControllerTab
from app.server.guard import guard_callback
from app.server.hand_env_tab import HandEnvTab
from app.server.logs_tab import LogsTab
from app.server.map_tab import MapTab
from app.server.number_entry import install as install_number_entry
from app.server.panel_ranges import LANE_COLORS, PLOT_WINDOW, SPEEDS
from app.server.plot_range import MIN_SPAN, y_range
from app.server.presets_tab import PresetsTab
from app.server.robust_tab import RobustTab
from app.server.scenario_tab import ScenarioTab

log = logging.getLogger(__name__)

def _y_scale(rng: tuple[float, float]):
    """A fixed uPlot y scale on ``rng`` (see :mod:`app.server.plot_range`)."""
    return up.Scale(auto=False, range=(float(rng[0]), float(rng[1])))


def _tab_widget(tab: str, name: str) -> property:
    """The widget ``name`` of the tab ``tab``, read through the app (``app.sliders`` is
    ``app.controller_tab.sliders``): the handles the app keeps for tests and scripts."""
    return property(lambda self: getattr(getattr(self, tab), name),
                    doc=f"``{tab}.{name}`` (read only)")


class PanelMixin:
    """Widgets of :class:`~app.server.app.TunerApp` (expects ``self.server``, ``self.sim``)."""

    server: Any
    sim: Any

    # the tabs' widgets, read through the app (each tab's class lists its own)
    variant_dropdown = _tab_widget("controller_tab", "variant_dropdown")
    compare_checkbox = _tab_widget("controller_tab", "compare_checkbox")
    compare_dropdowns = _tab_widget("controller_tab", "compare_dropdowns")
    mode_dropdown = _tab_widget("controller_tab", "mode_dropdown")
    plant_note = _tab_widget("controller_tab", "plant_note")
    joint_dropdown = _tab_widget("controller_tab", "joint_dropdown")
    mixed_note = _tab_widget("controller_tab", "mixed_note")
    sliders = _tab_widget("controller_tab", "sliders")
    scale_number = _tab_widget("controller_tab", "scale_number")
    scale_button = _tab_widget("controller_tab", "scale_button")
    revert_button = _tab_widget("controller_tab", "revert_button")
    retune_checkbox = _tab_widget("controller_tab", "retune_checkbox")
    vo_folder = _tab_widget("controller_tab", "vo_folder")
    vo_numbers = _tab_widget("controller_tab", "vo_numbers")
    task_folder = _tab_widget("controller_tab", "task_folder")
    task_sliders = _tab_widget("controller_tab", "task_sliders")
    hand_numbers = _tab_widget("hand_env_tab", "hand_numbers")
    ground_checkbox = _tab_widget("hand_env_tab", "ground_checkbox")
    hold_checkbox = _tab_widget("hand_env_tab", "hold_checkbox")
    release_button = _tab_widget("hand_env_tab", "release_button")
    env_dropdown = _tab_widget("hand_env_tab", "env_dropdown")
    env_stiffness = _tab_widget("hand_env_tab", "env_stiffness")
    env_position = _tab_widget("hand_env_tab", "env_position")
    scenario_dropdown = _tab_widget("scenario_tab", "scenario_dropdown")
    fd_number = _tab_widget("scenario_tab", "fd_number")
    fd_switch_text = _tab_widget("scenario_tab", "fd_switch_text")
    fd_period = _tab_widget("scenario_tab", "fd_period")
    amp_number = _tab_widget("scenario_tab", "amp_number")
    freq_number = _tab_widget("scenario_tab", "freq_number")
    scenario_button = _tab_widget("scenario_tab", "scenario_button")
    stop_script_button = _tab_widget("scenario_tab", "stop_script_button")
    preset_dropdown = _tab_widget("presets_tab", "preset_dropdown")
    load_button = _tab_widget("presets_tab", "load_button")
    export_format = _tab_widget("presets_tab", "export_format")
    export_button = _tab_widget("presets_tab", "export_button")
    import_button = _tab_widget("presets_tab", "import_button")

    # ------------------------------------------------------------------ plumbing
    def refusal_text(self, handle, value) -> str | None:
        """The panel's wording of a value the guard refused (app/server/guard.py), or None
        for the guard's own (the Controller tab words its gain sliders' refusals)."""
        return self.controller_tab.refusal_text(handle, value)

    def guarded(self, fn: Callable) -> Callable:
        """Wrap a callback: refused values and errors become notifications
        (:func:`app.server.guard.guard_callback`; the client's value itself was checked
        before viser stored it, :class:`app.server.guard.ClientGuard`)."""
        return guard_callback(self, fn)

    def bind(self, handle, fn: Callable) -> None:
        """Bind ``fn``, guarded, to the widget ``handle`` (its upload, click or update)."""
        for method in ("on_upload", "on_click", "on_update"):
            bind = getattr(type(handle), method, None)
            if bind is not None:
                getattr(handle, method)(self.guarded(fn))
                return
        raise TypeError(f"cannot bind a callback to {type(handle).__name__}")

    @contextlib.contextmanager
    def syncing(self) -> Iterator[None]:
        """Inside this block widgets are set from the simulation: their callbacks do not run
        (the guard skips them while ``_syncing``)."""
        # A depth count, not a saved flag: the display thread and a callback may sync at once,
        # and restoring a saved True when the other finished first left every callback
        # skipped for good (seen under the hostile suite's load).
        with self._sync_lock:
            self._sync_depth += 1
            self._syncing = True
        try:
            yield
        finally:
            with self._sync_lock:
                self._sync_depth -= 1
                self._syncing = self._sync_depth > 0

    # ------------------------------------------------------------------ layout
    def build_panel(self) -> None:
        """Create every widget (server-scoped: all tabs share them)."""
        gui = self.server.gui
        gui.configure_theme(control_width="large", dark_mode=False, show_logo=False)
        self.status = gui.add_markdown("starting…")
        self.number_entry = install_number_entry(gui)  # number boxes commit on Enter / blur
        # the coloured one of the two is the state in force (_show_play_state)
        self.play_button = gui.add_button("play", color="gray")
        self.pause_button = gui.add_button("■ paused", color="orange")
        self.step_button = gui.add_button("single step", hint="pause and advance one sample (1 ms)")
        self.reset_button = gui.add_button("reset", hint="every lane back to rest at home")
        self.speed_dropdown = gui.add_dropdown(
            "speed",
            tuple(SPEEDS),
            initial_value="real time (1×)",
            hint="sim seconds per wall second",
        )
        self.bind(self.play_button, lambda e: self.sim.play())
        self.bind(self.pause_button, lambda e: self.sim.pause())
        self.bind(self.step_button, lambda e: (self.sim.pause(), self.sim.single_step(1)))
        self.bind(self.reset_button, lambda e: self.sim.reset())
        self.bind(self.speed_dropdown, self._on_speed)

        tabs = gui.add_tab_group()

        def tab(title: str, cls):
            with tabs.add_tab(title):  # the tab's class adds its controls inside it
                return cls(self)

        self.controller_tab = tab("Controller", ControllerTab)
        self.hand_env_tab = tab("Hand & env", HandEnvTab)
        self.scenario_tab = tab("Scenario", ScenarioTab)
        self.presets_tab = tab("Presets", PresetsTab)
        self.map_tab = tab("Map", MapTab)
        self.robust_tab = tab("Robust", RobustTab)
        self.logs_tab = tab("Logs", LogsTab)  # load a log, replay, fit (app/server/logs_tab.py)
        self.tabs = tabs
        # Live signals in their own window (bottom left, movable), so plots stay in view
        # while the controls are edited.
        self.live_panel = gui.add_panel()
        with self.live_panel.add_tab("Live signals"):
            self.plot_joint = gui.add_dropdown("plot joint", ("1",), initial_value="1")
            self.plots = {}
            for sig, title in (
                ("tau", f"τ: servo output [N·m] (last {PLOT_WINDOW:g} s)"),
                ("f", "f: measured force [N·m]"),
                ("p", "p: joint position [rad]"),
            ):
                self.plots[sig] = self._add_plot(title)
            self.readout = gui.add_markdown("")
            self.lane_reset_buttons = []
            for i in range(3):
                b = gui.add_button(f"reset lane {i + 1}", color="red", visible=False)
                self.bind(b, functools.partial(self._on_reset_lane, i))
                self.lane_reset_buttons.append(b)
        # docked, the 3D view is the space between the two panels (nothing drawn under them)
        self.live_panel.dock_left()
        self.live_panel.set_width(420)
        gui.main_panel.dock_right()
        self.rerun_link = gui.add_markdown(self._rerun_text())
        self.sync_panel()

    def _add_plot(self, title: str):
        x = np.array([-PLOT_WINDOW, 0.0])
        series = [up.Series(label="t − now [s]")]
        data = [x]
        for i in range(3):
            series.append(
                up.Series(label=f"lane {i + 1}", stroke=LANE_COLORS[i], width=1.5, show=True)
            )
            data.append(np.zeros(2))
        return self.server.gui.add_uplot(
            tuple(data),
            tuple(series),
            title=title,
            height=115,
            scales={
                "x": up.Scale(time=False, auto=False, range=(-PLOT_WINDOW, 0.0)),
                "y": _y_scale((-0.5, 0.5)),  # set from the data (app.server.plot_range)
            },
            axes=(up.Axis(space=40), up.Axis(size=52, space=18)),
            legend=up.Legend(show=True),
        )

    # ------------------------------------------------------------------ sync (sim -> widgets)
    def sync_panel(self) -> None:
        """Show the simulation's current values in every widget (no callbacks fire)."""
        with self.syncing():
            for tab in (self.controller_tab, self.presets_tab, self.hand_env_tab,
                        self.scenario_tab):
                tab.sync()
            self.speed_dropdown.value = next(
                (k for k, v in SPEEDS.items() if math.isclose(v, self.sim.speed)),
                self.speed_dropdown.value,
            )

    # ------------------------------------------------------------------ callbacks (widgets -> sim)
    def _on_speed(self, event) -> None:
        self.sim.speed = SPEEDS[self.speed_dropdown.value]
    def _on_reset_lane(self, i: int, event) -> None:
        lanes = self.sim.lanes
        if i < len(lanes):
            self.sim.reset(lane=lanes[i].name)
    # ------------------------------------------------------------------ readouts
    def _rerun_text(self) -> str:
        live = getattr(self.sim, "live", None)
        if live is None:
            why = getattr(self.sim, "live_error", None)
            if why:
                return "**rerun**: not running: `{}`".format(str(why).replace("`", "'"))
            return "**rerun**: off"
        url = getattr(live, "viewer_url", None)
        if url:
            return f"**rerun**: [open the viewer (1 kHz signals)]({url})"
        path = getattr(live, "path", None)
        if path:
            return f"**rerun**: recording to `{path}`"
        if getattr(live, "mode", None) == "spawn":
            return "**rerun**: streaming to the native viewer"
        return "**rerun**: off"

    def sync_rerun_line(self) -> None:
        """Show the rerun line anew when it changed (rerun stopped since, say)."""
        text = self._rerun_text()
        if self.rerun_link.content != text:
            self.rerun_link.content = text

    def update_readouts(self, snap: dict) -> None:
        """Status line, per-lane τ / f table, saturating joints, diverged lanes."""
        if snap["playing"]:
            speed = (
                f"real-time factor ×{snap['realtime_factor']:.2f} (headroom "
                f"×{snap['capacity']:.1f})"
            )
        elif getattr(self.sim, "finished", False):
            speed = f"**finished** (the scenario's {self.sim.scenario_end:g} s; play goes on)"
        else:
            speed = "paused"
        self.status.content = (
            f"**t** = {snap['t']:.2f} s · {speed} · missed samples {snap['missed_steps']}"
        )
        self._show_play_state(bool(snap["playing"]))
        self._close_lane_notices()
        lines = ["| lane | τ [N·m] | f [N·m] | saturated |", "|---|---|---|---|"]
        for i, lane in enumerate(snap["lanes"]):
            tau = " ".join(f"{x:+.1f}" for x in lane["tau"])
            f = " ".join(f"{x:+.1f}" for x in lane["f"])
            sat = ", ".join(str(k + 1) for k, s in enumerate(lane["saturated"]) if s) or "–"
            name = lane["name"] + (" **(diverged)**" if lane["diverged"] else "")
            lines.append(f"| {name} | {tau} | {f} | {sat} |")
            if i < len(self.lane_reset_buttons):
                b = self.lane_reset_buttons[i]
                if b.visible != lane["diverged"]:
                    b.visible = lane["diverged"]
                    b.label = f"reset {lane['name']}"
        for b in self.lane_reset_buttons[len(snap["lanes"]) :]:
            if b.visible:
                b.visible = False
        note = self._friction_note(snap)
        self.readout.content = "\n".join(lines) + (f"\n\n<small>{note}</small>" if note else "")

    def _friction_note(self, snap: dict) -> str:
        """Say when a lane's τ is friction being held: at rest (every joint slower than
        1 mrad/s) a nonzero τ within the joint's Coulomb bound is what the servo's integral
        pushes against static friction, which holds it (nothing moves)."""
        held = []
        for sl, lane in zip(self.sim.lanes, snap["lanes"]):
            c = np.ravel(getattr(sl.plant, "coulomb", np.zeros(0)))
            active = np.ravel(getattr(sl.plant, "active", np.arange(c.size)))
            tau = np.ravel(lane["tau"])
            if c.size == 0 or active.size != tau.size or lane["diverged"]:
                continue
            bound = c[active]
            v = np.ravel(getattr(sl.plant, "v", np.ones(c.size)))
            at_rest = v.size == c.size and float(np.abs(v[active]).max()) < 1e-3  # rad/s
            joints = [j for j in range(tau.size)
                      if at_rest and 0.05 < abs(tau[j]) <= bound[j] * (1 + 1e-3)]
            if joints:
                held.append((lane["name"], joints, bound))
        if not held:
            return ""
        name, joints, bound = held[0]
        which = ", ".join(str(j + 1) for j in joints)
        limits = ", ".join(f"{bound[j]:g}" for j in joints)
        return (f"At rest, τ of joint {which} ({name}) is friction being held: within the "
                f"Coulomb bound ({limits} N·m), static friction holds what the integral term "
                "wound up, and nothing moves.")

    def _show_play_state(self, playing: bool) -> None:
        """The button of the state in force is the coloured one and says so."""
        want = (("▶ playing", "green"), ("pause", "gray")) if playing else (
            ("play", "gray"), ("■ paused", "orange"))
        for b, (label, color) in zip((self.play_button, self.pause_button), want):
            if b.label != label:
                b.label = label
            if b.color != color:
                b.color = color

    def _close_lane_notices(self) -> None:
        """Close the "lane diverged" notifications of lanes that are no longer diverged
        (reset, rebuilt, another preset)."""
        notices = getattr(self, "lane_notices", None)
        if not notices:
            return
        diverged = {sl.name for sl in self.sim.lanes if sl.diverged}
        for name in [n for n in notices if n not in diverged]:
            for h in notices.pop(name):
                try:
                    h.remove()
                except Exception:  # noqa: BLE001 - the tab may be gone
                    pass

    def update_plots(self, history: dict) -> None:
        """τ, f, p of the plotted joint for every lane, downsampled to ≤ 500 points."""
        try:
            j = int(self.plot_joint.value) - 1
        except ValueError:
            j = 0
        names = list(history)
        lanes = list(history.values())
        if not lanes or lanes[0]["t"].size < 2:
            return
        n = min(h["t"].size for h in lanes)
        stride = max(1, n // 500)
        t = lanes[0]["t"][-n:][::-1][::stride][::-1]  # thinned from the newest sample back
        t = t - lanes[0]["t"][-1]  # seconds before now: [-PLOT_WINDOW, 0]
        for sig, plot in self.plots.items():
            ys = []
            for i in range(3):
                if i < len(lanes):
                    a = lanes[i][sig][-n:, min(j, lanes[i][sig].shape[1] - 1)][::-1][::stride][::-1]
                    ys.append(np.where(np.isfinite(a), a, np.nan))
                else:
                    ys.append(np.full(t.shape, np.nan))
            shown = [y for y, lane in zip(ys, range(3)) if lane < len(lanes)]
            ranges = self.__dict__.setdefault("_y_ranges", {})
            rng = y_range(shown, MIN_SPAN[sig], ranges.get(sig))
            if rng != ranges.get(sig):  # a new y scale rebuilds the chart: only on a change
                ranges[sig] = rng
                plot.scales = {**plot.scales, "y": _y_scale(rng)}
            plot.data = (t, *ys)
            series = list(plot.series)
            changed = False
            for i in range(3):
                label = names[i] if i < len(lanes) else f"lane {i + 1}"
                show = i < len(lanes)
                s = dict(series[i + 1])
                if s.get("label") != label or s.get("show") != show:
                    s["label"], s["show"] = label, show
                    series[i + 1] = s
                    changed = True
            if changed:
                plot.series = tuple(series)
