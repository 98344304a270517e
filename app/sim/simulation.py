"""The web app's simulation: lanes, live parameters and a real-time thread, no viser inside.

The viser side (``app/server/app.py``) only edits parameters here and draws
:meth:`Simulation.snapshot`; every control computation runs in :mod:`app.run.loop`'s
:class:`~app.run.loop.Lane` (docs/design.md: a thin UI). Everything is testable headless with
:meth:`Simulation.advance`.

Stepping them (headless with :meth:`Simulation.advance`, divergence, rerun blocks) is here;
pacing them to real time (the thread, play / pause / speed, the real-time figures) is the
simulation's :class:`app.sim.clock.Clock`, ``Simulation.clock``.
"""

from __future__ import annotations

import dataclasses
import queue
import threading
import warnings
from typing import Sequence

import numpy as np

from app.io.presets import Preset, PresetError, for_robot
from app.sim.clock import RUNAWAY_POSITION, Clock, SimEvent, SimInputError
from app.sim.editing import LiveEditing
from app.sim.history import History
from app.sim.lanes import (
    DEFAULT_COMPARE,
    LaneFactory,
    SimConfig,
    SimLane,
    default_lane_factory,
    default_preset,
    scripted_motion,
)
from app.sim.modes import ModeSwitching
from app.sim.snapshot import Snapshots
from controllers import LABELS, GainWarning


def _clock_attribute(name: str, doc: str, settable: bool = False) -> property:
    """A :class:`Simulation` property that is its :class:`Clock`'s attribute ``name``."""

    def get(self):
        return getattr(self.clock, name)

    def set_(self, value) -> None:
        setattr(self.clock, name, value)

    return property(get, set_ if settable else None, doc=doc)


def _clock_method(name: str, doc: str):
    """A :class:`Simulation` method that calls its :class:`Clock`'s method ``name``."""

    def method(self) -> None:
        getattr(self.clock, name)()

    method.__name__ = method.__qualname__ = name
    method.__doc__ = doc
    return method


class Simulation(LiveEditing, ModeSwitching, Snapshots):
    """Lanes of the web app stepped together, with live parameters (the contract in docs/design.md).

    Args:
        preset: the starting state (plant, gains, virtual object, hand, environment,
            scenario); default :func:`default_preset`.
        live: an ``app.traces.LiveStream`` that receives 1 kHz blocks, or None.
        config: how the simulation runs (:class:`SimConfig`).
        lane_factory: ``f(preset, variants) -> list[Lane]`` (default
            :func:`app.io.presets.build_lanes`).
        robot: run every preset on this arm (``--robot``: an example-robot-data name or a
            URDF / MJCF file); None: the preset's own robot (a 1-DOF preset: the current
            robot, at first ``ur5``).
        tool_frame: the tool frame of every preset (``--tool-frame``), or None.
    """

    def __init__(
        self,
        preset: Preset | None = None,
        live=None,
        config: SimConfig | None = None,
        lane_factory: LaneFactory | None = None,
        robot: str | None = None,
        tool_frame: str | None = None,
    ) -> None:
        self.config = config or SimConfig()
        self.robot = robot
        self.tool_frame = tool_frame
        self._lock = threading.RLock()
        self._lane_factory = lane_factory or default_lane_factory
        self.live = live
        self.live_error: str | None = None  # why rerun is not running (could not start, stopped)
        self.events: queue.Queue[SimEvent] = queue.Queue()
        self.lanes: list[SimLane] = []
        self.generation = 0  # bumped whenever the lanes are rebuilt (the scene redraws)
        self._hand_displacement: np.ndarray | None = None
        self._motion = None
        self.t = 0.0
        self.k = 0
        self.finished = False  # the scenario reached its duration (see scenario_end)
        #: The real-time thread and its figures (play / pause / speed are delegated below).
        self.clock = Clock(self._lock, step=self._step_n, after_block=self._log_rerun,
                           samples=lambda: self.k, dt=lambda: self.dt, events=self.events,
                           speed=self.config.speed, block_steps=self.config.block_steps)
        self.apply_preset(preset if preset is not None else default_preset())

    # ------------------------------------------------------------------ the clock
    playing = _clock_attribute("playing", "Whether the clock's thread advances time.")
    speed = _clock_attribute("speed", "Sim seconds per wall second (1 = real time, 0.1 = slow "
                             "motion).", settable=True)
    realtime_factor = _clock_attribute(
        "realtime_factor", "Sim seconds per wall second over the last second while playing.")
    capacity = _clock_attribute(
        "capacity", "Sim seconds per second of compute (how far above real time).")
    missed_steps = _clock_attribute(
        "missed_steps", "Samples dropped in this run because the thread fell behind real time.",
        settable=True)
    play = _clock_method("play", "Run in real time × :attr:`speed` (with :meth:`start`).")
    pause = _clock_method("pause", "Stop advancing time (state kept).")
    start = _clock_method("start", "Start the clock's thread, which paces the lanes to real "
                          "time × speed.")
    stop = _clock_method("stop", "Stop the clock's thread (state kept).")

    # ------------------------------------------------------------------ stepping
    def single_step(self, n: int = 1) -> None:
        """Advance exactly ``n`` samples (paused stepping)."""
        with self._lock:
            self._step_n(int(n))

    def advance(self, seconds: float) -> None:
        """Step ``seconds`` of simulated time now (headless: tests, bench)."""
        n = int(round(seconds / self.dt))
        while n > 0:
            m = min(n, 100)
            with self._lock:
                done = self._step_n(m)
            n -= m
            self._log_rerun()
            if done < m:  # the scenario finished: stop there, as playing does
                return

    def _step_n(self, n: int) -> int:
        """Step every live lane ``n`` samples (lock held); returns the samples stepped
        (fewer when the scenario reaches its end, :meth:`_finish`)."""
        dt = self.dt
        scripted = self.scenario.hand_motion != "none"
        end = None if self.finished else self.scenario_end
        for i in range(n):
            if end is not None and self.t >= end - 0.5 * dt:
                self._finish(end)
                return i
            t = self.t
            if scripted:
                d = self._script_displacement(t)
                for sl in self.lanes:
                    sl.plant.hand_target = sl.home_tool + d
            for sl in self.lanes:
                if sl.diverged:
                    continue
                try:
                    sample = sl.lane.step(t)
                except (ArithmeticError, ValueError, np.linalg.LinAlgError, RuntimeError) as exc:
                    self._diverge(sl, f"{type(exc).__name__}: {exc}")
                    continue
                h = sl.history
                h.append(t, sample)
                if sl.lane.diverged:
                    self._diverge(sl, "the arm's state is not finite or ran away")
                elif h.pending >= h.CHUNK - 1 and not h.pending_bounded(RUNAWAY_POSITION):
                    # the virtual object (p_d) ran away: checked once per history chunk
                    self._diverge(sl, f"the virtual object ran away (|p_d| > {RUNAWAY_POSITION:g})")
            self.k += 1
            self.t = self.k * dt
        return n

    def _finish(self, end: float) -> None:
        """The scenario ran its duration: pause once and say so (play goes on past it)."""
        self.finished = True
        self.clock.playing = False  # lock held (the clock's pause() would take it again)
        self.events.put(
            SimEvent(
                "finished",
                f"scenario {self.scenario.kind} finished at t = {end:g} s (its duration); "
                "press play to go on past it, or reset",
            )
        )

    def _diverge(self, sl: SimLane, reason: str) -> None:
        sl.diverged, sl.reason = True, reason
        self.events.put(
            SimEvent(
                "diverged",
                f"lane {sl.name} diverged at t = {self.t:.3f} s "
                f"({reason}); it is paused, press reset",
                sl.name,
            )
        )

    def _log_rerun(self, force: bool = False) -> None:
        """Send the samples logged since the last block to rerun (``rr.send_columns``)."""
        if self.live is None:
            return
        for sl in self.lanes:
            h = sl.history
            if not force and (h.count - sl.logged) * self.dt < self.config.rerun_block_seconds:
                continue
            if h.count == sl.logged:
                continue
            t, signals, end = h.since(sl.logged)
            sl.logged = end
            try:
                self.live.log_block(sl.name, t, signals)
            except Exception as exc:  # noqa: BLE001 - rerun trouble must not stop the sim
                self.live_error = f"rerun logging stopped: {exc}"
                self.events.put(SimEvent("error", self.live_error))
                self.live = None
                return


    # ------------------------------------------------------------------ state & presets
    def apply_preset(self, preset: Preset, compare: bool = False) -> None:
        """Load a preset (validated); on failure raise :class:`PresetError`, change nothing.

        The preset is fitted to the robot once, here (:func:`app.io.presets.for_robot`): a
        1-DOF preset runs on the arm's base joint, an arm preset on ``robot`` if one was
        given. With ``compare`` the preset's ``compare`` lanes run side by side, else its
        ``variant``.
        """
        if not isinstance(preset, Preset):
            raise PresetError(f"expected a Preset, got {type(preset).__name__}")
        preset = for_robot(preset, self._robot_for(preset), self.tool_frame)
        compare_variants = tuple(preset.compare) if len(preset.compare) == 3 else DEFAULT_COMPARE
        variants = self._variants_for(preset, preset.variant, compare, compare_variants)
        lanes = self._make_lanes(preset, variants)
        with self._lock:
            self.preset = preset
            self.loaded_preset = preset  # what "revert to preset" goes back to
            self._profiles: dict[str, np.ndarray] = {}
            self.variant = preset.variant
            self.compare = bool(compare)
            self.compare_variants = compare_variants
            self.gains = preset.gains
            self.virtual_object = preset.virtual_object
            self.scenario = preset.scenario
            self._install(lanes)

    def _robot_for(self, preset: Preset) -> str | None:
        """The robot ``preset`` runs on: ``--robot``, else its own, else the current one."""
        if self.robot is not None:
            return self.robot
        if preset.plant.get("kind") == "arm":
            return None
        current = getattr(self, "preset", None)
        return current.plant.get("robot", "ur5") if current is not None else "ur5"

    @staticmethod
    def _variants_for(preset, variant, compare, compare_variants) -> tuple[str, ...]:
        return tuple(compare_variants) if compare else (variant,)

    def _make_lanes(self, preset: Preset, variants: Sequence[str]) -> list[SimLane]:
        """Build lanes for ``variants`` (outside the lock: loading a robot takes a while)."""
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", GainWarning)
            try:
                loops = self._lane_factory(preset, list(variants))
            except PresetError:
                raise
            except (ValueError, TypeError, KeyError) as exc:
                raise PresetError(f"{preset.name}: {exc}") from None
        out = []
        n = len(loops)
        for i, (variant, loop) in enumerate(zip(variants, loops)):
            loop.name = LABELS[variant]
            offset = (
                np.array([0.0, (i - (n - 1) / 2.0) * self.config.lane_spacing, 0.0])
                if n > 1
                else np.zeros(3)
            )
            dof = loop.plant.dof
            cap = int(round(self.config.history_seconds / preset.dt))
            out.append(
                SimLane(
                    name=loop.name,
                    variant=variant,
                    lane=loop,
                    offset=offset,
                    home_tool=np.zeros(3),
                    history=History(cap, dof),
                )
            )
        return out

    def _install(self, lanes: list[SimLane]) -> None:
        """Replace the lanes and reset them (call with the lock held)."""
        self.lanes = lanes
        self.generation += 1
        self._reset_locked()
        if self.live is not None:
            try:
                self.live.reset_blueprint([sl.name for sl in lanes], self.joint_names)
            except Exception as exc:  # noqa: BLE001 - rerun trouble must not stop the sim
                self.live_error = f"rerun disabled: {exc}"
                self.events.put(SimEvent("error", self.live_error))
                self.live = None

    def _rebuild(self, preset: Preset | None = None, variants: Sequence[str] | None = None) -> None:
        preset = preset or self.preset
        variants = variants or self._variants_for(
            preset, self.variant, self.compare, self.compare_variants
        )
        with self._lock:
            preset = dataclasses.replace(
                preset, gains=self.gains, virtual_object=self.virtual_object, scenario=self.scenario
            )
        lanes = self._make_lanes(preset, variants)
        with self._lock:
            self.preset = preset
            self._install(lanes)

    @property
    def dt(self) -> float:
        """Sample time T [s]."""
        return self.preset.dt

    @property
    def dof(self) -> int:
        """Servo coordinates per lane (6 in joint-space mode, 1 in base-joint mode)."""
        return self.lanes[0].plant.dof

    @property
    def mode(self) -> str:
        """ "joint_space" (Exp. IV), "base_joint" (Exp. I-III on the arm) or "task_space"
        (every joint moves, one virtual object for the tool pose, :mod:`app.run.task_space`)."""
        if self.virtual_object.space == "task":
            return "task_space"
        return self.preset.plant.get("mode", "joint_space")

    @property
    def joint_names(self) -> list[str]:
        """Names of the servo coordinates."""
        plant = self.lanes[0].plant
        names = list(getattr(plant, "joint_names", []))
        if len(names) != plant.dof:
            names = (
                names[: plant.dof]
                if len(names) > plant.dof
                else [f"joint{i + 1}" for i in range(plant.dof)]
            )
        return names
    # ------------------------------------------------------------------ the hand handle
    @property
    def hand_displacement(self) -> np.ndarray | None:
        """Hand target relative to the home tool point [m] (3,), or None (hand released)."""
        with self._lock:  # set together with the lanes' hand targets (see the setter)
            d = self._hand_displacement
        return None if d is None else d.copy()

    @hand_displacement.setter
    def hand_displacement(self, value) -> None:
        d = None
        if value is not None:
            d = np.asarray(value, dtype=float).reshape(3)
            if not np.all(np.isfinite(d)):
                raise SimInputError("hand displacement must be finite")
        # one critical section: a reader that sees the new displacement also sees every
        # lane's hand target moved (the drag callback runs on viser's thread)
        with self._lock:
            self._hand_displacement = d
            if self.scenario.hand_motion == "none":
                self._apply_hand(d)

    def _apply_hand(self, d: np.ndarray | None) -> None:
        for sl in self.lanes:
            sl.plant.hand_target = None if d is None else sl.home_tool + d

    def _script_displacement(self, t: float) -> np.ndarray | None:
        """Scripted hand displacement of the scenario at time ``t`` [s] (Exp. III / IV):
        :class:`plants.hand.BackAndForth` along ``hand_axis`` or :class:`plants.hand.Circle`
        about the home tool point in the plane normal to ``hand_normal``."""
        sc = self.scenario
        if sc.hand_motion == "none":
            return self._hand_displacement
        motion = self._motion
        if motion is None or motion[0] is not sc:
            motion = self._motion = (sc, scripted_motion(sc))
        kind, obj, axis = motion[1]
        if kind == "back_and_forth":
            return obj.target(t) * axis
        return obj.target(t)

    # ------------------------------------------------------------------ lanes: reset
    def reset(self, lane: str | None = None) -> None:
        """Restart every lane (or one lane by name) from rest at its home configuration."""
        with self._lock:
            if lane is None:
                self._reset_locked()
                return
            for sl in self.lanes:
                if sl.name == lane:
                    self._reset_lane(sl)

    @property
    def scenario_end(self) -> float | None:
        """Where a scripted scenario ends [s]: the ``duration`` of one whose hand is scripted
        (Exp. III, IV; the sim pauses there once, :attr:`finished`); None for a free hand or
        a force schedule (Exp. I, II), which play for ever. Played past its duration, exp4's
        arm drifts until a lane diverges (README, *The web app*)."""
        sc = self.scenario
        return None if sc.hand_motion == "none" else float(sc.duration)

    def _reset_locked(self) -> None:
        self.t, self.k = 0.0, 0
        self.finished = False
        for sl in self.lanes:
            self._reset_lane(sl)
        self.clock.restart()

    def _reset_lane(self, sl: SimLane) -> None:
        plant = sl.plant
        plant.reset()
        plant.hand_target = None
        sl.home_tool = np.array(plant.tool_position(), dtype=float).copy()
        sl.lane.f_d = self.scenario.f_d_schedule()
        sl.lane.reset()
        sl.history = History(sl.history.capacity, plant.dof)
        sl.logged = 0
        d = (
            self._script_displacement(self.t)
            if self.scenario.hand_motion != "none"
            else self._hand_displacement
        )
        plant.hand_target = None if d is None else sl.home_tool + d
        # last: a thread that sees the lane live again sees its new history and state (CI
        # saw a reader take the old history's count after diverged went False)
        sl.diverged, sl.reason = False, ""
