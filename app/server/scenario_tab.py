"""The panel's Scenario tab: the experiment to run (Exp. I-IV or a free hand), its f_d
schedule and scripted hand motion, start and stop."""

from __future__ import annotations

import dataclasses

from app.io.presets import for_robot, list_presets, load_preset
from app.server.panel_ranges import SCENARIOS


class ScenarioTab:
    """The Scenario tab's widgets and callbacks (built inside the tab, by the panel).

    Widgets: ``scenario_dropdown``, ``fd_number``, ``fd_switch_text``, ``fd_period``,
    ``amp_number``, ``freq_number``, ``scenario_button``, ``stop_script_button``.
    """

    def __init__(self, app) -> None:
        self.app, self.sim = app, app.sim
        gui = app.server.gui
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
        app.bind(self.scenario_dropdown, self._on_scenario_choice)
        app.bind(self.scenario_button, self._on_start_scenario)
        app.bind(self.stop_script_button, self._on_stop_scenario)

    def sync(self) -> None:
        """Show the simulation's scenario (called by ``sync_panel``)."""
        sim = self.sim
        sc = sim.scenario
        self.fd_number.value = float(sc.f_d)
        self.fd_switch_text.value = ", ".join(f"{x:g}" for x in sc.f_d_switch)
        self.fd_period.value = float(sc.f_d_period)
        self.amp_number.value = float(sc.hand_amplitude)
        self.freq_number.value = float(sc.hand_frequency)

    def _scenario_source(self, label: str):
        """``(preset or None, scenario)`` for a scenario choice (preset run on the arm)."""
        name, fallback = SCENARIOS[label]
        if name is not None and name in list_presets():
            robot = self.sim.preset.plant.get("robot", "ur5")
            preset = for_robot(load_preset(name), robot)
            return preset, preset.scenario
        return None, dataclasses.replace(self.sim.scenario, **fallback)

    def _on_scenario_choice(self, event) -> None:
        _, sc = self._scenario_source(self.scenario_dropdown.value)
        with self.app.syncing():
            self.fd_number.value = float(sc.f_d)
            self.fd_switch_text.value = ", ".join(f"{x:g}" for x in sc.f_d_switch)
            self.fd_period.value = float(sc.f_d_period)
            self.amp_number.value = float(sc.hand_amplitude)
            self.freq_number.value = float(sc.hand_frequency)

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
            self.app.notify("Loading", f"{label}: preset {preset.name}…", auto_close=2.0)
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
        self.app.sync_panel()

    def _on_stop_scenario(self, event) -> None:
        self.sim.set_scenario(kind="free", hand_motion="none", f_d=0.0, f_d_switch=())
        self.app.release_hand()
        with self.app.syncing():
            self.scenario_dropdown.value = tuple(SCENARIOS)[0]
        self.app.sync_panel()
