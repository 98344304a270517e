"""The control panel: every widget edits a parameter of the Simulation, nothing else.

Built by :class:`app.server.app.TunerApp` (this module only lays out widgets and binds
their callbacks to ``Simulation`` setters). Every callback is wrapped: a refused value
(``ValueError`` from the validators) shows its one-line message as a notification to the
tab that sent it and the widget snaps back to the value in force; any other exception is
reported the same way and never reaches viser's worker thread.
"""

from __future__ import annotations

import dataclasses
import functools
import logging
import math
from typing import Any, Callable

import numpy as np

from app.server.plot_range import MIN_SPAN, y_range
from controllers import GAIN_FIELDS, LABELS, VARIANTS

log = logging.getLogger(__name__)

#: Slider ranges (min, max, step). They cover the paper's 1-DOF values (K = 6e4 N/m,
#: B = 1e3, L = 9e4, M = 10, H = 0.4, J = 0.04, F = 20) and Table I (K up to 1e5 N·m/rad,
#: B up to 600, L up to 3e4, M up to 8, F 7..25, H = 0.2, J = 0.04).
GAIN_SLIDERS: dict[str, tuple[float, float, float]] = {
    "K": (0.0, 200000.0, 100.0),
    "B": (0.0, 3000.0, 1.0),
    "L": (0.0, 200000.0, 100.0),
    "M": (0.0, 20.0, 0.1),
    "H": (0.0, 1.0, 0.005),
    "J": (0.0, 0.2, 0.001),
    "F": (0.5, 50.0, 0.5),
}
#: Units per gain in joint-space mode (rotational reading of footnote 1).
JOINT_UNITS = {
    "K": "N·m/rad",
    "B": "N·m·s/rad",
    "L": "N·m/(rad·s)",
    "M": "kg·m²",
    "H": "s",
    "J": "s²",
    "F": "N·m",
}
SPEEDS = {
    "real time (1×)": 1.0,
    "slow motion (0.25×)": 0.25,
    "slow motion (0.1×)": 0.1,
    "0.5×": 0.5,
    "2×": 2.0,
}
MODE_LABELS = {"6-DOF joint space": "joint_space", "task space": "task_space",
               "base joint": "base_joint"}
#: Sliders of the task-space virtual object: (min, max, step, hint).
TASK_SLIDERS = {
    "m_t": (0.5, 200.0, 0.5, "task-space mass [kg], > 0 (all three axes)"),
    "b_t": (0.0, 1000.0, 1.0, "task-space damping [N·s/m], ≥ 0"),
    "m_r": (0.01, 5.0, 0.01, "rotational inertia [kg·m²], > 0 (driven by the torque)"),
    "b_r": (0.0, 20.0, 0.05, "rotational damping [N·m·s/rad], ≥ 0"),
}
#: Scenario choices: the shipped preset that sets the experiment up (run on the arm; a
#: 1-DOF preset on its base joint, see app.io.base_joint), and the scenario fields used
#: when that preset is not shipped.
SCENARIOS: dict[str, tuple[str | None, dict]] = {
    "free (drag the hand)": (None, dict(kind="free", hand_motion="none", f_d=0.0, f_d_switch=())),
    "Exp I: f_d −8 / −3 N against the pole (base joint)": (
        "exp1-pole",
        dict(kind="exp1", hand_motion="none", f_d_switch=(-5.0, -1.9)),
    ),
    "Exp I on the rubber sheet (base joint)": (
        "exp1-rubber",
        dict(kind="exp1", hand_motion="none", f_d_switch=(-5.0, -1.9)),
    ),
    "Exp II: approach the pole, constant f_d (base joint)": (
        "exp2-pole",
        dict(kind="exp2", hand_motion="none", f_d=-3.1, f_d_switch=()),
    ),
    "Exp III: hand back and forth 1 Hz (base joint)": (
        "exp3",
        dict(
            kind="exp3",
            hand_motion="back_and_forth",
            hand_amplitude=0.1,
            hand_frequency=1.0,
            f_d=0.0,
            f_d_switch=(),
        ),
    ),
    "Exp IV: hand draws a circle (6-DOF)": (
        "exp4",
        dict(
            kind="exp4",
            hand_motion="circle",
            hand_amplitude=0.1,
            hand_frequency=1.0 / 2.4,
            hand_normal=(0.0, 0.0, 1.0),
            f_d=0.0,
            f_d_switch=(),
        ),
    ),
}
#: Signals drawn in the in-page plots.
PLOT_SIGNALS = ("tau", "f", "p")
#: Seconds the in-page plots show. Their x axis is time relative to the newest sample,
#: on a fixed range [-PLOT_WINDOW, 0]: viser's uPlot keeps an auto-ranged x axis at the
#: same *relative* bounds across data updates, and after the chart is re-created (the
#: panel resizing as the page loads) those bounds drift, so a "last 5 s" plot could show
#: 30-165 s with the data squeezed into its left edge. A fixed range never drifts.
PLOT_WINDOW = 5.0
LANE_COLORS = ("#1f77b4", "#d62728", "#2ca02c")


def env_defaults(kind: str, tool) -> dict:
    """Where a new wall or pole goes: 4 cm in front of the tool (wall facing the robot) or
    beside it on the −y side, the way the base joint swings (Exp. I–III)."""
    x, y, _ = (float(c) for c in tool)
    if kind == "wall":
        return {"point": [x + 0.04, 0.0, 0.0], "normal": [-1.0, 0.0, 0.0], "stiffness": 2e4}
    return {"center": [x, y - 0.05], "stiffness": 2e4}


def _y_scale(rng: tuple[float, float]):
    """A fixed uPlot y scale on ``rng`` (see :mod:`app.server.plot_range`)."""
    import viser.uplot as up

    return up.Scale(auto=False, range=(float(rng[0]), float(rng[1])))


def gain_label(name: str) -> str:
    """A gain slider's label: the name and its joint-space unit, "K [N·m/rad]"."""
    return f"{name} [{JOINT_UNITS[name]}]"


def gain_range_text(name: str) -> str:
    """The one statement of a gain's ranges, shown in its hint and in its refusals: the
    panel's (the slider and its box) and the controller's (what a preset file may hold)."""
    lo, hi, _ = GAIN_SLIDERS[name]
    return (f"the panel takes [{lo:g}, {hi:g}]; a preset file may set any value in "
            f"{GAIN_FIELDS[name][0]}")


def label_to_variant(label: str) -> str:
    """ "PSMC2+AFF" -> "psmc2+aff"."""
    for v, lab in LABELS.items():
        if lab == label:
            return v
    raise ValueError(f"unknown scheme {label!r}; schemes are {', '.join(LABELS.values())}")


class PanelMixin:
    """Widgets of :class:`~app.server.app.TunerApp` (expects ``self.server``, ``self.sim``)."""

    server: Any
    sim: Any

    # ------------------------------------------------------------------ plumbing
    def guarded(self, fn: Callable) -> Callable:
        """Wrap a callback: refused values and errors become notifications
        (:func:`app.server.guard.guard_callback`; the client's value itself was checked
        before viser stored it, :class:`app.server.guard.ClientGuard`)."""
        from app.server.guard import guard_callback

        return guard_callback(self, fn)

    def _on(self, handle, fn: Callable) -> None:
        for method in ("on_upload", "on_click", "on_update"):
            bind = getattr(type(handle), method, None)
            if bind is not None:
                getattr(handle, method)(self.guarded(fn))
                return
        raise TypeError(f"cannot bind a callback to {type(handle).__name__}")

    # ------------------------------------------------------------------ layout
    def build_panel(self) -> None:
        """Create every widget (server-scoped: all tabs share them)."""
        gui = self.server.gui
        gui.configure_theme(control_width="large", dark_mode=False, show_logo=False)
        self.status = gui.add_markdown("starting…")
        from app.server.number_entry import install as install_number_entry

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
        self._on(self.play_button, lambda e: self.sim.play())
        self._on(self.pause_button, lambda e: self.sim.pause())
        self._on(self.step_button, lambda e: (self.sim.pause(), self.sim.single_step(1)))
        self._on(self.reset_button, lambda e: self.sim.reset())
        self._on(self.speed_dropdown, self._on_speed)

        tabs = gui.add_tab_group()
        with tabs.add_tab("Controller"):
            self._build_controller()
        with tabs.add_tab("Hand & env"):
            self._build_hand_env()
        with tabs.add_tab("Scenario"):
            self._build_scenario()
        with tabs.add_tab("Presets"):
            self._build_presets()
        with tabs.add_tab("Map"):
            from app.server.map_tab import MapTab

            self.map_tab = MapTab(self)
        with tabs.add_tab("Robust"):
            from app.server.robust_tab import RobustTab

            self.robust_tab = RobustTab(self)
        with tabs.add_tab("Logs"):  # load a log, replay, fit plant (app/server/logs_tab.py)
            from app.server.logs_tab import LogsTab

            self.logs_tab = LogsTab(self)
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
                self._on(b, functools.partial(self._on_reset_lane, i))
                self.lane_reset_buttons.append(b)
        # docked, the 3D view is the space between the two panels (nothing drawn under them)
        self.live_panel.dock_left()
        self.live_panel.set_width(420)
        gui.main_panel.dock_right()
        self.rerun_link = gui.add_markdown(self._rerun_text())
        self.sync_panel()

    def _build_controller(self) -> None:
        gui = self.server.gui
        labels = tuple(LABELS[v] for v in VARIANTS)
        self.variant_dropdown = gui.add_dropdown(
            "scheme",
            labels,
            initial_value=LABELS[self.sim.variant],
            hint="internal position servo (Sec. V-A)",
        )
        self.compare_checkbox = gui.add_checkbox(
            "compare 3 lanes", False, hint="three arms side by side, same gains, one hand"
        )
        self.compare_dropdowns = []
        for i, v in enumerate(self.sim.compare_variants):
            d = gui.add_dropdown(f"lane {i + 1}", labels, initial_value=LABELS[v], visible=False)
            self._on(d, self._on_compare_variant)
            self.compare_dropdowns.append(d)
        self.mode_dropdown = gui.add_dropdown(
            "mode",
            tuple(MODE_LABELS),
            hint="6-DOF joint-space admittance (Exp. IV), task space (one virtual object "
            "for the tool pose, IK to the joints) or base joint only, others locked (Exp. I–III)",
        )
        self.plant_note = gui.add_markdown("")
        self.joint_dropdown = gui.add_dropdown(
            "joint",
            ("all joints",),
            initial_value="all joints",
            hint="which joint the sliders edit; with 'all joints' a slider shows the largest "
            "joint's value and moving it scales every joint by the same factor, so per-joint "
            "values (Table I) keep their ratios",
        )
        self.mixed_note = gui.add_markdown("")
        self.sliders = {}
        for name, (lo, hi, step) in GAIN_SLIDERS.items():
            rng, meaning = GAIN_FIELDS[name]
            unit = meaning.split(",")[0]
            hint = (f"{meaning.split(', ', 1)[1]} [{JOINT_UNITS[name]} per joint; {unit} in "
                    f"the 1-DOF reading]; {gain_range_text(name)}")
            s = gui.add_slider(gain_label(name), min=lo, max=hi, step=step, initial_value=lo,
                               hint=hint)
            s._unit = unit  # type: ignore[attr-defined]
            self._on(s, functools.partial(self._on_gain, name))
            self.sliders[name] = s
        self.scale_number = gui.add_number(
            "all joints ×", 1.0, step=0.05, hint="multiply K, B, L, M of every joint"
        )
        self.scale_button = gui.add_button("apply scale")
        self.revert_button = gui.add_button(
            "revert to preset", hint="gains and virtual object back to the loaded preset's"
        )
        self.retune_checkbox = gui.add_checkbox(
            "bumpless retune", self.sim.retune == "bumpless",
            hint="on a gain change, shift the servo's integral state so that τ goes on from "
            "what the old gains would have output (controllers/retune.py); off: the paper's "
            "law, τ jumps by about ΔK·∇a/T + ΔL·a")
        self._on(self.retune_checkbox, lambda e: self.sim.set_retune(
            "bumpless" if self.retune_checkbox.value is True else "paper"))
        self.vo_folder = gui.add_folder("Virtual object (6)")  # joint-space modes only
        with self.vo_folder:
            self.vo_numbers = {
                "m": gui.add_number("m", 1.0, step=0.01, hint="virtual mass [kg or kg·m²], > 0"),
                "b": gui.add_number(
                    "b", 1.0, step=0.01, hint="virtual damping [N·s/m or N·m·s/rad], ≥ 0"
                ),
            }
        self.task_folder = gui.add_folder("Task-space object (6)/(40)", visible=False)
        with self.task_folder:
            self.task_sliders = {}
            for key, (lo, hi, step, hint) in TASK_SLIDERS.items():
                h = gui.add_slider(key, min=lo, max=hi, step=step, initial_value=lo, hint=hint,
                                   visible=False)
                self._on(h, functools.partial(self._on_task_object, key))
                self.task_sliders[key] = h
        self._on(self.variant_dropdown, self._on_variant)
        self._on(self.compare_checkbox, self._on_compare)
        self._on(self.mode_dropdown, self._on_mode)
        self._on(self.joint_dropdown, lambda e: self.sync_panel())
        self._on(self.scale_button, self._on_scale)
        self._on(self.revert_button, self._on_revert)
        for key, h in self.vo_numbers.items():
            self._on(h, functools.partial(self._on_virtual_object, key))

    def _build_hand_env(self) -> None:
        gui = self.server.gui
        hand = self._hand_params()
        self.hand_numbers = {
            "stiffness": gui.add_number(
                "hand stiffness", hand["stiffness"], step=10.0, hint="K_h [N/m], ≥ 0"
            ),
            "damping": gui.add_number(
                "hand damping", hand["damping"], step=1.0, hint="D_h [N·s/m], ≥ 0"
            ),
            "max_force": gui.add_number(
                "hand force cap", hand["max_force"], step=1.0, hint="safety cap on |h| [N], > 0"
            ),
        }
        for key, h in self.hand_numbers.items():
            self._on(h, functools.partial(self._on_hand, key))
        self.ground_checkbox = gui.add_checkbox(
            "ground (floor contact)",
            self.sim.ground,
            hint="the floor under the base (the grid): the tool point, the elbow and the "
            "wrist meet it",
        )
        self._on(self.ground_checkbox, lambda e: self.sim.set_ground(self.ground_checkbox.value))
        self.hold_checkbox = gui.add_checkbox(
            "hold after release", False, hint="keep the hand on the handle when you let go"
        )
        self.release_button = gui.add_button("release hand")
        self._on(self.release_button, lambda e: self.release_hand())
        self.env_dropdown = gui.add_dropdown(
            "environment",
            ("none", "wall", "pole"),
            initial_value=self.sim.environment.get("kind", "none"),
        )
        self.env_stiffness = gui.add_number(
            "env stiffness", 1e4, step=100.0, hint="contact stiffness [N/m], ≥ 0"
        )
        self.env_position = gui.add_vector3(
            "env position",
            (0.75, 0.0, 0.0),
            step=0.01,
            hint="wall: a point of the plane; pole: axis (x, y) [m]",
        )
        self._on(self.env_dropdown, self._on_env)
        self._on(self.env_stiffness, self._on_env)
        self._on(self.env_position, self._on_env)

    def _build_scenario(self) -> None:
        gui = self.server.gui
        self.scenario_dropdown = gui.add_dropdown(
            "scenario", tuple(SCENARIOS), initial_value=tuple(SCENARIOS)[0]
        )
        sc = self.sim.scenario
        self.fd_number = gui.add_number(
            "f_d", sc.f_d, step=0.1, hint="constant desired force [N or N·m] (Exp. II)"
        )
        self.fd_switch_text = gui.add_text(
            "f_d switch",
            ", ".join(f"{x:g}" for x in sc.f_d_switch),
            hint="values cycled every period, e.g. -8, -3 (Exp. I)",
        )
        self.fd_period = gui.add_number("f_d period", sc.f_d_period, step=0.05, hint="[s], > 0")
        self.amp_number = gui.add_number(
            "hand amplitude",
            sc.hand_amplitude,
            step=0.01,
            hint="back-and-forth amplitude / circle radius [m]",
        )
        self.freq_number = gui.add_number(
            "hand frequency", sc.hand_frequency, step=0.05, hint="[Hz]"
        )
        self.scenario_button = gui.add_button("start scenario", hint="restart from rest and play")
        self.stop_script_button = gui.add_button("stop script (free hand)")
        self._on(self.scenario_dropdown, self._on_scenario_choice)
        self._on(self.scenario_button, self._on_start_scenario)
        self._on(self.stop_script_button, self._on_stop_scenario)

    def _build_presets(self) -> None:
        from app.io.presets import list_presets

        gui = self.server.gui
        names = tuple(list_presets()) or ("(none shipped)",)
        loaded = self.sim.preset.name
        self.preset_dropdown = gui.add_dropdown(
            "preset", names, initial_value=loaded if loaded in names else names[0]
        )
        self.load_button = gui.add_button("load preset")
        from app.io.export import FORMATS

        self.export_format = gui.add_dropdown(
            "export format", FORMATS, initial_value="toml",
            hint="toml: this tool's preset; json: the same data; yaml: a ros2_control-style "
            "parameter file (--params-file); c: a header for controllers/c/psmc2.h")
        self.export_button = gui.add_button("export")
        self.import_button = gui.add_upload_button(
            "import (TOML, YAML, JSON)", mime_type=".toml,.yaml,.yml,.json,text/plain,*/*"
        )
        self._on(self.load_button, self._on_load_preset)
        self._on(self.export_button, self._on_export)
        self._on(self.import_button, self._on_import)

    def _add_plot(self, title: str):
        import viser.uplot as up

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
    def _hand_params(self) -> dict[str, float]:
        from plants.hand import HandParams

        hp = HandParams(**self.sim.hand)
        return {"stiffness": hp.stiffness, "damping": hp.damping, "max_force": hp.max_force}

    def selected_joint(self) -> int | None:
        """Index of the joint the sliders edit, or None for all joints."""
        v = self.joint_dropdown.value
        if v == "all joints":
            return None
        return int(v.split(" ")[0]) - 1

    def sync_panel(self) -> None:
        """Show the simulation's current values in every widget (no callbacks fire)."""
        self._syncing = True
        try:
            sim = self.sim
            names = sim.joint_names
            joint_opts = (
                ("all joints",) + tuple(f"{i + 1} {n}" for i, n in enumerate(names))
                if sim.dof > 1
                else (f"1 {names[0]}",)
            )
            if tuple(self.joint_dropdown.options) != joint_opts:
                self.joint_dropdown.options = joint_opts
                self.joint_dropdown.value = joint_opts[0]
                plot_opts = tuple(str(i + 1) for i in range(sim.dof))
                self.plot_joint.options = plot_opts
                self.plot_joint.value = plot_opts[0]
            j = self.selected_joint()
            if j is None:  # all joints: the largest value; moving a slider scales them all
                view = sim.all_joints_view()
                values = {n: v for n, (v, _) in view.items()}
                mixed = [n for n, (_, m) in view.items() if m]
                self.mixed_note.content = (
                    f"<small>per-joint values differ for {', '.join(mixed)}: the sliders "
                    "show the largest, moving one scales every joint</small>"
                    if mixed
                    else ""
                )
            else:
                values = sim.joint_gains(j)
                vo = sim.virtual_object
                values["m"] = float(np.ravel(vo.m)[min(j, np.size(vo.m) - 1)])
                values["b"] = float(np.ravel(vo.b)[min(j, np.size(vo.b) - 1)])
                self.mixed_note.content = ""
            for name, s in self.sliders.items():
                lo, hi = s.min, s.max
                s.value = float(min(max(values[name], lo), hi))
            self.vo_numbers["m"].value = values["m"]
            self.vo_numbers["b"].value = values["b"]
            if sim.preset.name in self.preset_dropdown.options:
                self.preset_dropdown.value = sim.preset.name
            self.variant_dropdown.value = LABELS[sim.variant]
            self.compare_checkbox.value = sim.compare
            self.retune_checkbox.value = sim.retune == "bumpless"
            for d, v in zip(self.compare_dropdowns, sim.compare_variants):
                d.value = LABELS[v]
                d.visible = sim.compare
            self.variant_dropdown.disabled = sim.compare
            mode_label = {v: k for k, v in MODE_LABELS.items()}[sim.mode]
            self.mode_dropdown.value = mode_label
            task = sim.mode == "task_space"
            task_vo = sim.virtual_object
            for key, h in self.task_sliders.items():
                lo, hi = h.min, h.max
                h.value = float(min(max(np.ravel(getattr(task_vo, key))[0], lo), hi))
                h.visible = task
            for h in self.vo_numbers.values():
                h.visible = not task
            self.task_folder.visible, self.vo_folder.visible = task, not task
            self.plant_note.content = self._plant_text()
            for key, value in self._hand_params().items():
                self.hand_numbers[key].value = float(value)
            self.ground_checkbox.value = sim.ground
            env = sim.environment
            self.env_dropdown.value = env.get("kind", "none")
            if "stiffness" in env:
                self.env_stiffness.value = float(env["stiffness"])
            pos = self._env_position(env)
            if pos is not None:
                self.env_position.value = tuple(float(x) for x in pos)
            sc = sim.scenario
            self.fd_number.value = float(sc.f_d)
            self.fd_switch_text.value = ", ".join(f"{x:g}" for x in sc.f_d_switch)
            self.fd_period.value = float(sc.f_d_period)
            self.amp_number.value = float(sc.hand_amplitude)
            self.freq_number.value = float(sc.hand_frequency)
            self.speed_dropdown.value = next(
                (k for k, v in SPEEDS.items() if math.isclose(v, sim.speed)),
                self.speed_dropdown.value,
            )
        finally:
            self._syncing = False

    def _plant_text(self) -> str:
        plant = self.sim.preset.plant
        gravity = plant.get("gravity", "compensated")
        note = {
            "compensated": "gravity compensated outside the bound F (|τ| ≤ F holds)",
            "zero": "no gravity",
            "uncompensated": "gravity acts on the servo",
        }
        from plants.robots import robot_notes

        robot, notes = robot_notes(plant.get("robot", "ur5"))
        return (
            f"<small>{robot} · preset *{self.sim.preset.name}* · "
            f"{note.get(gravity, gravity)}</small>"
            + "".join(f"<br><small>· {n}</small>" for n in notes)
        )

    @staticmethod
    def _env_position(env: dict) -> np.ndarray | None:
        for key in ("point", "center", "position"):
            if key in env:
                v = np.asarray(env[key], float).reshape(-1)
                return np.concatenate([v, np.zeros(3 - v.size)]) if v.size < 3 else v[:3]
        return None

    # ------------------------------------------------------------------ callbacks (widgets -> sim)
    def _on_speed(self, event) -> None:
        self.sim.speed = SPEEDS[self.speed_dropdown.value]

    def _gain_refusal(self, name: str, value) -> str:
        """The one refusal text of a gain value: what, that the value in force stays, and
        :func:`gain_range_text` (as the hint says)."""
        joint = self.selected_joint()
        now = (self.sim.all_joints_view()[name][0] if joint is None
               else self.sim.joint_gains(joint)[name])
        shown = f"{value:g}" if isinstance(value, (int, float)) else repr(value)[:40]
        return (f"{name} = {shown} {JOINT_UNITS[name]} not applied ({name} stays {now:g}): "
                f"{gain_range_text(name)}")

    def refusal_text(self, handle, value) -> str | None:
        """The panel's wording of a refusal by the guard (app/server/guard.py), or None for
        the guard's own: a gain slider's refusal says what its hint says."""
        for name, slider in self.sliders.items():
            if slider is handle:
                return self._gain_refusal(name, value)
        return None

    def _on_gain(self, name: str, event) -> None:
        value = float(event.target.value)
        lo, hi, _ = GAIN_SLIDERS[name]
        joint = self.selected_joint()
        if not (math.isfinite(value) and lo <= value <= hi):  # refuse, never clamp silently
            raise ValueError(self._gain_refusal(name, value))
        if joint is None:  # keep the per-joint ratios (Table I): scale, do not flatten
            self.sim.rescale_gains(**{name: value})
            self.sync_panel()
        else:
            self.sim.set_gains(joint=joint, **{name: value})

    def _on_scale(self, event) -> None:
        factor = float(self.scale_number.value)
        for name in ("K", "B", "L", "M"):  # the scaled gains must stay on their sliders
            hi = GAIN_SLIDERS[name][1]
            top = float(np.max(getattr(self.sim.gains, name))) * factor
            if not top <= hi:
                raise ValueError(f"×{factor:g} makes {name} = {top:g}, beyond the panel's "
                                 f"{hi:g}; not applied")
        self.sim.scale_gains(factor)
        self.sync_panel()

    def _on_revert(self, event) -> None:
        self.sim.revert_to_preset()
        self.sync_panel()
        self.notify("Reverted", f"gains and virtual object of preset {self.sim.preset.name!r}",
                    client=getattr(event, "client", None), auto_close=3.0)

    def _on_virtual_object(self, key: str, event) -> None:
        value = float(event.target.value)
        j = self.selected_joint()
        vo = self.sim.virtual_object
        current = np.asarray(getattr(vo, key), float)
        if j is None:  # all joints: scaled, per-joint ratios kept
            self.sim.rescale_virtual_object(**{key: value})
            self.sync_panel()
            return
        if current.ndim == 0:
            new = np.full(self.sim.dof, float(current))
        else:
            new = current.copy()
        new[j] = value
        self.sim.set_virtual_object(**{key: new})

    def _on_task_object(self, key: str, event) -> None:
        value = float(event.target.value)
        lo, hi, _, _ = TASK_SLIDERS[key]
        if not lo <= value <= hi:
            raise ValueError(f"{key} = {value:g} is outside the panel's range [{lo:g}, {hi:g}]; "
                             "not applied (a preset file may set other values)")
        self.sim.set_task_object(**{key: value})

    def _on_variant(self, event) -> None:
        self.sim.set_variant(label_to_variant(self.variant_dropdown.value))

    def _on_compare(self, event) -> None:
        self.notify("Rebuilding", "loading the lanes…", auto_close=2.0)
        self.sim.set_compare(self.compare_checkbox.value)
        self.sync_panel()

    def _on_compare_variant(self, event) -> None:
        variants = tuple(label_to_variant(d.value) for d in self.compare_dropdowns)
        self.sim.set_compare(self.sim.compare, variants)
        self.sync_panel()

    def _on_mode(self, event) -> None:
        label = self.mode_dropdown.value
        before = (self.sim.mode, self.sim.preset.name)
        self.notify("Rebuilding", "switching mode…", auto_close=2.0)
        self.sim.set_mode(MODE_LABELS[label])
        self.sync_panel()
        if (self.sim.mode, self.sim.preset.name) != before:
            loaded = (f"; its setup is preset {self.sim.preset.name!r}"
                      if self.sim.preset.name != before[1] else "")
            self.notify("Mode switched", f"{label}: every lane restarted from rest at home, "
                        f"t = 0{loaded}", auto_close=8.0)

    def _on_hand(self, key: str, event) -> None:
        self.sim.set_hand(**{key: float(event.target.value)})

    def _on_env(self, event) -> None:
        kind = self.env_dropdown.value
        if kind == "none":
            self.sim.set_environment(kind="none")
        elif self.sim.environment.get("kind") != kind:
            self.sim.set_environment(kind=kind, **env_defaults(kind, self.sim.lanes[0].home_tool))
        else:
            pos = [float(x) for x in self.env_position.value]
            values = {"kind": kind, "stiffness": float(self.env_stiffness.value)}
            values.update({"point": pos} if kind == "wall" else {"center": pos[:2]})
            self.sim.set_environment(**values)
        self.sync_panel()

    def _scenario_source(self, label: str):
        """``(preset or None, scenario)`` for a scenario choice (preset run on the arm)."""
        from app.io.presets import for_robot, list_presets, load_preset

        name, fallback = SCENARIOS[label]
        if name is not None and name in list_presets():
            robot = self.sim.preset.plant.get("robot", "ur5")
            preset = for_robot(load_preset(name), robot)
            return preset, preset.scenario
        return None, dataclasses.replace(self.sim.scenario, **fallback)

    def _on_scenario_choice(self, event) -> None:
        _, sc = self._scenario_source(self.scenario_dropdown.value)
        self._syncing = True
        try:
            self.fd_number.value = float(sc.f_d)
            self.fd_switch_text.value = ", ".join(f"{x:g}" for x in sc.f_d_switch)
            self.fd_period.value = float(sc.f_d_period)
            self.amp_number.value = float(sc.hand_amplitude)
            self.freq_number.value = float(sc.hand_frequency)
        finally:
            self._syncing = False

    def _on_start_scenario(self, event) -> None:
        label = self.scenario_dropdown.value
        text = self.fd_switch_text.value.strip()
        try:
            switch = tuple(float(x) for x in text.replace(";", ",").split(",") if x.strip())
        except ValueError:
            raise ValueError(
                f"f_d switch must be numbers separated by commas, got {text!r}"
            ) from None
        fields = dict(
            f_d=float(self.fd_number.value),
            f_d_switch=switch,
            f_d_period=float(self.fd_period.value),
            hand_amplitude=float(self.amp_number.value),
            hand_frequency=float(self.freq_number.value),
        )
        preset, sc = self._scenario_source(label)
        if preset is not None:
            self.notify("Loading", f"{label}: preset {preset.name}…", auto_close=2.0)
            self.sim.apply_preset(preset, compare=self.sim.compare)
            self.sim.set_scenario(**fields)
        else:
            _, fallback = SCENARIOS[label]
            if fallback.get("hand_motion") == "circle" and self.sim.mode != "joint_space":
                self.sim.set_mode("joint_space")
            if fallback.get("hand_motion") == "back_and_forth":  # along the base joint's arc
                x, y, _ = self.sim.lanes[0].home_tool
                fields["hand_axis"] = (-float(y), float(x), 0.0)
            self.sim.set_scenario(**{**fallback, **fields})
        self.sim.play()
        self.sync_panel()

    def _on_stop_scenario(self, event) -> None:
        self.sim.set_scenario(kind="free", hand_motion="none", f_d=0.0, f_d_switch=())
        self.release_hand()
        self._syncing = True
        try:
            self.scenario_dropdown.value = tuple(SCENARIOS)[0]
        finally:
            self._syncing = False
        self.sync_panel()

    def _on_reset_lane(self, i: int, event) -> None:
        lanes = self.sim.lanes
        if i < len(lanes):
            self.sim.reset(lane=lanes[i].name)

    def _on_load_preset(self, event) -> None:
        from app.io.presets import load_shipped_preset

        name = self.preset_dropdown.value  # a shipped preset's name, never a path
        self.notify("Loading", f"preset {name}…", auto_close=2.0)
        self.sim.apply_preset(load_shipped_preset(name))
        self.sync_panel()

    def _on_export(self, event) -> None:
        from app.io.export import SUFFIXES, export_format, export_text

        fmt = export_format(str(self.export_format.value), "")  # refuses an unknown format
        preset = self.sim.to_preset()
        text = export_text(preset, fmt)
        name = f"{preset.name or 'preset'}{SUFFIXES[fmt]}".replace(" ", "_")
        self.last_export = text
        client = getattr(event, "client", None)
        target = client if client is not None else self.server
        target.send_file_download(name, text.encode("utf-8"), save_immediately=True)

    def _on_import(self, event) -> None:
        from app.io.export import READERS
        from app.io.presets import parse_preset
        from plants.robots import only_robot_files

        upload = self.import_button.value
        name = str(upload.name or "<upload>")
        reader = READERS.get(name[name.rfind("."):].lower() if "." in name else "", parse_preset)
        running = (self.sim.robot, self.sim.preset.plant.get("robot"))  # the operator's robots
        with only_robot_files(running):  # a client's preset opens no other file
            preset = reader(upload.content, source=name)  # raises first
            self.sim.apply_preset(preset)
        self.sync_panel()
        self.notify(
            "Imported",
            f"preset {preset.name!r} from {upload.name}",
            client=getattr(event, "client", None),
            auto_close=4.0,
        )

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
