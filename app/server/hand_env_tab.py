"""The panel's Hand & env tab: the hand's spring-damper, the floor contact, hold / release, the
environment (none, wall, pole) and its stiffness and position."""

from __future__ import annotations

import functools

import numpy as np

from app.server.panel_ranges import env_defaults
from plants.hand import HandParams


class HandEnvTab:
    """The Hand & env tab's widgets and callbacks (built inside the tab, by the panel).

    Widgets: ``hand_numbers`` ("stiffness", "damping", "max_force"), ``ground_checkbox``,
    ``hold_checkbox``, ``release_button``, ``env_dropdown``, ``env_stiffness``,
    ``env_position``.
    """

    def __init__(self, app) -> None:
        self.app, self.sim = app, app.sim
        gui = app.server.gui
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
            app.bind(h, functools.partial(self._on_hand, key))
        self.ground_checkbox = gui.add_checkbox(
            "ground (floor contact)",
            self.sim.ground,
            hint="the floor under the base (the grid): the tool point, the elbow and the "
            "wrist meet it",
        )
        app.bind(self.ground_checkbox, lambda e: self.sim.set_ground(self.ground_checkbox.value))
        self.hold_checkbox = gui.add_checkbox(
            "hold after release", False, hint="keep the hand on the handle when you let go"
        )
        self.release_button = gui.add_button("release hand")
        app.bind(self.release_button, lambda e: app.release_hand())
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
        app.bind(self.env_dropdown, self._on_env)
        app.bind(self.env_stiffness, self._on_env)
        app.bind(self.env_position, self._on_env)

    def _hand_params(self) -> dict[str, float]:
        hp = HandParams(**self.sim.hand)
        return {"stiffness": hp.stiffness, "damping": hp.damping, "max_force": hp.max_force}

    def sync(self) -> None:
        """Show the simulation's hand and environment (called by ``sync_panel``)."""
        sim = self.sim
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

    @staticmethod
    def _env_position(env: dict) -> np.ndarray | None:
        for key in ("point", "center", "position"):
            if key in env:
                v = np.asarray(env[key], float).reshape(-1)
                return np.concatenate([v, np.zeros(3 - v.size)]) if v.size < 3 else v[:3]
        return None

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
        self.app.sync_panel()
