"""Reading the web app's simulation: the scene's snapshot, the plots' history, the events, and
the current state as a preset (what Export writes).

:class:`Snapshots` is one part of :class:`app.sim.Simulation` (the state it reads is declared
in :class:`app.sim.state.SimulationState`); it holds no state of its own. Every reader copies
under the simulation's lock.
"""

from __future__ import annotations

import dataclasses
import queue
from typing import Any

import numpy as np

from app.io.presets import Preset, parse_preset, preset_to_toml
from app.sim.clock import SimEvent
from app.sim.lanes import lane_target
from app.sim.state import SimulationState


class Snapshots(SimulationState):
    """The readers of :class:`app.sim.Simulation` (a part of it, see the module's docstring)."""

    def to_preset(self) -> Preset:
        """The current state as a validated preset (what Export writes)."""
        with self._lock:
            p = self.preset
            plant = dict(p.plant)
            preset = dataclasses.replace(
                p,
                variant=self.variant,
                compare=tuple(self.compare_variants),
                gains=self.gains,
                virtual_object=self.virtual_object,
                plant=plant,
                environment=dict(p.environment),
                hand=dict(p.hand),
                scenario=self.scenario,
            )
        return parse_preset(preset_to_toml(preset), source="<current state>")

    def snapshot(self) -> dict[str, Any]:
        """What the scene and the readouts show, copied under the lock.

        Returns:
            ``{"t", "playing", "realtime_factor", "capacity", "missed_steps", "lanes": [...]}``;
            each lane: name, variant, offset, q (full configuration), q_d (the virtual
            object's configuration, the ghost; in task space the IK's q_d), object_pose
            (task space: the object's (x_d, R_d); else None), tool, hand_target (None when
            released), f_sensor, f_hand, tau, f, p, p_d, saturated (per servo coordinate),
            diverged.
        """
        with self._lock:
            lanes = []
            for sl in self.lanes:
                plant = sl.plant
                last = sl.lane.last
                q = np.array(plant.q, dtype=float)
                lanes.append(
                    {
                        "name": sl.name,
                        "variant": sl.variant,
                        "offset": sl.offset.copy(),
                        "q": q,
                        "q_d": self._ghost(plant, q, lane_target(sl.lane)),
                        "object_pose": self._object_pose(sl.lane),
                        "tool": np.array(plant.tool_position(), dtype=float),
                        "home_tool": sl.home_tool.copy(),
                        "hand_target": None
                        if plant.hand_target is None
                        else np.array(plant.hand_target, dtype=float),
                        "f_sensor": np.array(getattr(plant, "f_sensor", np.zeros(3)), dtype=float),
                        "f_hand": np.array(getattr(plant, "f_hand", np.zeros(3)), dtype=float),
                        "tau": np.array(last.tau, dtype=float),
                        "f": np.array(last.f, dtype=float),
                        "p": np.array(last.p, dtype=float),
                        "p_d": np.array(last.p_d, dtype=float),
                        "saturated": np.array(last.saturated, dtype=bool),
                        "active_joints": self._active_joints(plant),
                        "diverged": sl.diverged,
                        "reason": sl.reason,
                    }
                )
            return {
                "t": self.t,
                "playing": self.playing,
                "speed": self.clock.speed,
                "realtime_factor": self.realtime_factor,
                "capacity": self.capacity,
                "missed_steps": self.missed_steps,
                "lanes": lanes,
            }

    @staticmethod
    def _active_joints(plant) -> np.ndarray:
        """Indices into q of the servo coordinates."""
        for name in ("active_joints", "active_idx", "active"):
            idx = getattr(plant, name, None)
            if idx is not None and not callable(idx):
                return np.asarray(idx, dtype=int).reshape(-1)
        return np.arange(plant.dof)

    @staticmethod
    def _object_pose(lane):
        """``(x_d, R_d)`` of a task-space lane's virtual object, None in joint space."""
        pose = getattr(lane, "object_pose", None)
        return pose() if callable(pose) else None

    def _ghost(self, plant, q: np.ndarray, p_d) -> np.ndarray:
        q_d = q.copy()
        p_d = np.asarray(p_d, dtype=float).reshape(-1)
        if np.all(np.isfinite(p_d)):
            q_d[self._active_joints(plant)] = p_d[: plant.dof]
        return q_d

    def history(self, seconds: float = 5.0, signals=None) -> dict[str, dict[str, np.ndarray]]:
        """Last ``seconds`` per lane: ``{lane: {"t", "p", "p_d", "tau", "f", ...}}`` (copies;
        ``signals`` limits the arrays returned, default all of :data:`History.SIGNALS`)."""
        with self._lock:
            out = {}
            for sl in self.lanes:
                t, d = sl.history.last(seconds, self.dt, signals)
                out[sl.name] = {"t": t, **d}
            return out

    def drain_events(self) -> list[SimEvent]:
        """All pending events (oldest first)."""
        out = []
        while True:
            try:
                out.append(self.events.get_nowait())
            except queue.Empty:
                return out
