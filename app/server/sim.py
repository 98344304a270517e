"""The web app's simulation: lanes, live parameters and a real-time thread, no viser inside.

The viser side (``app/server/app.py``) only edits parameters here and draws
:meth:`Simulation.snapshot`; every control computation runs in :mod:`app.run.loop`'s
:class:`~app.run.loop.Lane` (docs/design.md: a thin UI). Everything is testable headless with
:meth:`Simulation.advance`.

Stepping them (headless with :meth:`Simulation.advance`, divergence, rerun blocks) is here;
pacing them to real time (the thread, play / pause / speed, the real-time figures) is the
simulation's :class:`app.server.realtime.Clock`, ``Simulation.clock``.
"""

from __future__ import annotations

import dataclasses
import math
import queue
import threading
import warnings
from typing import Any, Callable, Sequence

import numpy as np

from app.io.presets import Preset, PresetError, Scenario, for_robot
from app.run.loop import Lane
from app.server.history import History
from app.server.realtime import (
    RUNAWAY_POSITION,
    Clock,
    SimEvent,
    SimInputError,
)
from controllers import (
    GAIN_FIELDS,
    LABELS,
    RETUNE_MODES,
    VARIANTS,
    GainError,
    Gains,
    GainWarning,
    make_controller,
)

#: Lanes of the compare switch (Sec. V: the paper's three internal servos).
DEFAULT_COMPARE = ("psmc2+aff", "psmc+aff", "spid+aff")
MODES = ("joint_space", "base_joint", "task_space")
ENV_KINDS = ("none", "wall", "pole")

LaneFactory = Callable[[Preset, Sequence[str]], list]


@dataclasses.dataclass(frozen=True)
class SimConfig:
    """How the web app's simulation runs (not part of a preset).

    Attributes:
        speed: sim seconds per wall second (1 = real time, 0.1 = slow motion).
        history_seconds: history kept per lane for the in-page plots [s].
        lane_spacing: distance between the compare lanes' bases along y [m].
        block_steps: samples stepped per lock acquisition by the real-time thread.
        rerun_block_seconds: sim time between rerun log blocks [s].
    """

    speed: float = 1.0
    history_seconds: float = 10.0
    lane_spacing: float = 1.25
    block_steps: int = 10
    rerun_block_seconds: float = 0.1

    def __post_init__(self) -> None:
        for name in (
            "speed",
            "history_seconds",
            "lane_spacing",
            "block_steps",
            "rerun_block_seconds",
        ):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name} = {v!r} is out of range; allowed range (0, inf)")


@dataclasses.dataclass
class SimLane:
    """One lane of the web app: an :class:`app.run.loop.Lane` plus what the scene needs.

    Attributes:
        name: label shown in the scene and the plots (the paper's scheme name).
        variant: one of :data:`controllers.VARIANTS`.
        lane: the closed loop (servo, admittance, plant).
        offset: position of this arm's base in the scene [m], shape (3,).
        home_tool: tool point at reset in the arm's own frame [m]; the hand displacement
            is applied relative to it.
        diverged: the lane is paused because its state stopped being finite or ran away.
    """

    name: str
    variant: str
    lane: Lane
    offset: np.ndarray
    home_tool: np.ndarray
    history: History
    diverged: bool = False
    reason: str = ""
    logged: int = 0

    @property
    def plant(self):
        """The lane's plant (an ``plants.arm.Arm``)."""
        return self.lane.plant


def default_preset() -> Preset:
    """The default: UR5, joint-space admittance, PSMC2+AFF (the shipped ``default`` if any)."""
    from app.io.presets import list_presets, load_preset

    if "default" in list_presets():
        return load_preset("default")
    return Preset(
        name="default",
        description="UR5, joint-space admittance, PSMC2+AFF",
        plant={"kind": "arm", "robot": "ur5", "mode": "joint_space"},
        environment={"kind": "none"},
    )


def _build_lanes(preset: Preset, variants: Sequence[str]) -> list:
    from app.io.presets import build_lanes

    return build_lanes(preset, variants)


def _make_motion(sc: Scenario):
    """The scripted hand motion of a scenario as ``(kind, motion, unit axis)``."""
    from plants.hand import BackAndForth, Circle

    if sc.hand_motion == "back_and_forth":
        axis = np.asarray(sc.hand_axis, float)
        axis = axis / (np.linalg.norm(axis) or 1.0)
        return (
            "back_and_forth",
            BackAndForth(
                amplitude=sc.hand_amplitude,
                frequency=max(sc.hand_frequency, 1e-6),
                fade_in=sc.hand_fade_in,
            ),
            axis,
        )
    return (
        "circle",
        Circle(
            center=(0.0, 0.0, 0.0),
            radius=sc.hand_amplitude,
            period=1.0 / max(sc.hand_frequency, 1e-6),
            normal=tuple(sc.hand_normal),
            fade_in=sc.hand_fade_in,
        ),
        None,
    )


def _check_gain_names(values) -> None:
    """GainError naming the first field of ``values`` that is not a gain (K B L M H J F)."""
    for name in values:
        if name not in GAIN_FIELDS:
            raise GainError(f"unknown gain {name!r}; gains are {', '.join(GAIN_FIELDS)}")


def _per_joint(value, dof: int) -> np.ndarray:
    return np.broadcast_to(np.asarray(value, dtype=float), (dof,)).copy()


class Simulation:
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
        self._lane_factory = lane_factory or _build_lanes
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
    @property
    def playing(self) -> bool:
        """Whether the clock's thread advances time."""
        return self.clock.playing

    @property
    def speed(self) -> float:
        """Sim seconds per wall second (1 = real time, 0.1 = slow motion)."""
        return self.clock.speed

    @speed.setter
    def speed(self, value: float) -> None:
        self.clock.speed = value

    @property
    def realtime_factor(self) -> float:
        """Sim seconds per wall second over the last second while playing."""
        return self.clock.realtime_factor

    @property
    def capacity(self) -> float:
        """Sim seconds per second of compute (how far above real time)."""
        return self.clock.capacity

    @property
    def missed_steps(self) -> int:
        """Samples dropped in this run because the thread fell behind real time."""
        return self.clock.missed_steps

    @missed_steps.setter
    def missed_steps(self, value: int) -> None:
        self.clock.missed_steps = value

    def play(self) -> None:
        """Run in real time × :attr:`speed` (with :meth:`start`)."""
        self.clock.play()

    def pause(self) -> None:
        """Stop advancing time (state kept)."""
        self.clock.pause()

    def start(self) -> None:
        """Start the clock's thread, which paces the lanes to real time × speed."""
        self.clock.start()

    def stop(self) -> None:
        """Stop the clock's thread (state kept)."""
        self.clock.stop()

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
        from app.io.presets import parse_preset, preset_to_toml

        return parse_preset(preset_to_toml(preset), source="<current state>")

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

    # ------------------------------------------------------------------ controller
    def set_gains(self, joint: int | None = None, **values: float) -> Gains:
        """Change gains from the next control step, for all lanes.

        Args:
            joint: index of the servo coordinate to change, or None for all joints.
            **values: fields of :class:`controllers.Gains` (K, B, L, M, H, J, F).

        Raises:
            GainError: unknown field or value out of range (nothing is changed).
        """
        _check_gain_names(values)
        with self._lock:
            dof = self.dof
            if joint is not None and not (
                isinstance(joint, (int, np.integer)) and 0 <= joint < dof
            ):
                raise GainError(f"joint = {joint!r} is out of range; allowed range [0, {dof - 1}]")
            changes = {}
            for name, value in values.items():
                try:
                    value = float(value)
                except (TypeError, ValueError):
                    raise GainError(f"{name} must be a number, got {value!r}") from None
                current = getattr(self.gains, name)
                if joint is None:
                    changes[name] = value  # the same on every joint: a scalar
                else:
                    arr = _per_joint(current, dof)
                    arr[joint] = value
                    changes[name] = arr
            return self._apply_gains(self.gains.replace, changes, values)

    def _rescaled(self, name: str, current, value: float):
        """``current`` (scalar or per joint) scaled so that its largest magnitude becomes
        ``value``: the per-joint ratios are kept. All zero: the last non-zero ratios seen for
        ``name`` (else every joint gets ``value``), so going through 0 loses nothing."""
        if np.ndim(current) == 0:
            return value
        cur = np.asarray(current, dtype=float)
        ref = float(np.abs(cur).max())
        if ref > 0.0:
            profile = cur / ref
            self._profiles[name] = profile
        else:
            profile = self._profiles.get(name, np.ones_like(cur))
        return profile * value

    def rescale_gains(self, **values: float) -> Gains:
        """The "all joints" sliders: each field of every joint scaled by one factor so that
        the largest joint's value becomes the value given; per-joint ratios (Table I's
        values) are kept. A scalar field is simply set.

        Raises:
            GainError: unknown field or value out of range (nothing is changed).
        """
        _check_gain_names(values)
        with self._lock:
            changes = {}
            for name, value in values.items():
                try:
                    value = float(value)
                except (TypeError, ValueError):
                    raise GainError(f"{name} must be a number, got {value!r}") from None
                changes[name] = self._rescaled(name, getattr(self.gains, name), value)
            return self._apply_gains(self.gains.replace, changes, values)

    def _apply_gains(self, build, changes: dict, values) -> Gains:
        """``build(**changes)`` validated, then given to every lane (lock held)."""
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", GainWarning)
            gains = build(**changes)
            for sl in self.lanes:
                sl.lane.servo.gains = gains
        if {"H", "J"} & set(values) and caught:  # J > H²/4: said once, when H or J moves
            self.events.put(SimEvent("warning", str(caught[0].message)))
        self.gains = gains
        return gains

    def all_joints_view(self) -> dict[str, tuple[float, bool]]:
        """What the "all joints" sliders show: per field its largest magnitude over the
        joints, and whether the joints differ (``mixed``); likewise ``m`` and ``b``."""
        with self._lock:
            out = {}
            fields = [(n, getattr(self.gains, n)) for n in GAIN_FIELDS]
            fields += [("m", self.virtual_object.m), ("b", self.virtual_object.b)]
            for name, v in fields:
                a = _per_joint(v, self.dof)
                out[name] = (float(np.abs(a).max()), bool(np.ptp(a) > 0.0))
            return out

    def revert_to_preset(self) -> None:
        """Gains and virtual object back to the loaded preset's, live (the arm keeps its
        state; from the next step)."""
        with self._lock:
            p = self.loaded_preset
            dof = self.dof
            sizes = [np.size(getattr(p.gains, n)) for n in GAIN_FIELDS]
            sizes += [np.size(p.virtual_object.m), np.size(p.virtual_object.b)]
            if any(n not in (1, dof) for n in sizes):
                raise SimInputError(
                    f"preset {p.name!r} has per-joint values for another mode; load it again"
                )
            self._apply_gains(lambda: p.gains, {}, ())
            vo = dataclasses.replace(p.virtual_object, space=self.virtual_object.space)
            for sl in self.lanes:  # the mode stays: the object of the running space
                if vo.space == "task":
                    sl.lane.admittance.set_params(vo.m_t, vo.b_t, vo.m_r, vo.b_r)
                else:
                    sl.lane.admittance.set_params(vo.m, vo.b)
            self.virtual_object = vo
            self._profiles = {}

    def scale_gains(self, factor: float, fields: Sequence[str] = ("K", "B", "L", "M")) -> Gains:
        """Multiply ``fields`` of every joint by ``factor`` (> 0) (the "all joints" scale)."""
        try:
            factor = float(factor)
        except (TypeError, ValueError):
            raise GainError(f"scale must be a number, got {factor!r}") from None
        if not (math.isfinite(factor) and factor > 0):
            raise GainError(f"scale = {factor!r} is out of range; allowed range (0, inf)")
        with self._lock:
            changes = {f: np.asarray(getattr(self.gains, f)) * factor for f in fields}
            changes = {f: (float(v) if v.ndim == 0 else v) for f, v in changes.items()}
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", GainWarning)
                gains = self.gains.replace(**changes)
                for sl in self.lanes:
                    sl.lane.servo.gains = gains
            self.gains = gains
            return gains

    def joint_gains(self, joint: int = 0) -> dict[str, float]:
        """The gains of one servo coordinate as floats (what the sliders show)."""
        with self._lock:
            return {
                n: float(_per_joint(getattr(self.gains, n), self.dof)[joint]) for n in GAIN_FIELDS
            }

    def set_variant(self, variant: str) -> None:
        """Swap the servo scheme of the single lane live (the plant keeps its state)."""
        if variant not in VARIANTS:
            raise SimInputError(f"variant {variant!r} is not one of {', '.join(VARIANTS)}")
        with self._lock:
            self.variant = variant
            if self.compare:
                return
            sl = self.lanes[0]
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", GainWarning)
                servo = make_controller(variant, self.gains, self.dt, sl.plant.dof,
                                        retune=self.preset.retune)
            servo.reset(self._lane_p_d(sl.lane).copy(), sl.plant.position())
            sl.lane.servo = servo
            sl.variant, sl.name = variant, LABELS[variant]
            sl.lane.name = sl.name

    @property
    def retune(self) -> str:
        """What a live gain change does: ``"paper"`` (τ jumps) or ``"bumpless"``."""
        return self.preset.retune

    def set_retune(self, mode: str) -> None:
        """Switch the bumpless retune (controllers.retune) on or off for every lane."""
        if mode not in RETUNE_MODES:
            raise SimInputError(f"retune {mode!r} is not one of {', '.join(RETUNE_MODES)}")
        with self._lock:
            self.preset = dataclasses.replace(self.preset, retune=mode)
            for sl in self.lanes:
                sl.lane.servo.set_retune(mode)

    def set_compare(self, on: bool, variants: Sequence[str] | None = None) -> None:
        """Run three lanes side by side (``variants``, default PSMC2+AFF, PSMC+AFF, SPID+AFF)."""
        variants = tuple(variants) if variants is not None else self.compare_variants
        for v in variants:
            if v not in VARIANTS:
                raise SimInputError(f"variant {v!r} is not one of {', '.join(VARIANTS)}")
        if not 1 <= len(variants) <= 3:
            raise SimInputError("compare takes 1 to 3 variants")
        self.compare = bool(on)
        self.compare_variants = variants
        self._rebuild()

    def rescale_virtual_object(self, m=None, b=None) -> None:
        """The "all joints" m and b: every joint scaled so the largest becomes the value
        given (per-joint ratios kept, as :meth:`rescale_gains`)."""
        with self._lock:
            vo = self.virtual_object
            self.set_virtual_object(
                m=None if m is None else self._rescaled("m", vo.m, float(m)),
                b=None if b is None else self._rescaled("b", vo.b, float(b)),
            )

    def set_virtual_object(self, m=None, b=None) -> None:
        """Virtual object mass m [kg] (> 0) and damping b [N·s/m] (≥ 0) of (6), live."""
        with self._lock:
            vo = self.virtual_object
            try:
                new = dataclasses.replace(vo, m=vo.m if m is None else m,
                                          b=vo.b if b is None else b)
                if vo.space == "joint":  # in task space the joint object waits, unused
                    for sl in self.lanes:
                        sl.lane.admittance.set_params(new.m, new.b)
            except GainError:
                if vo.space == "joint":
                    for sl in self.lanes:
                        sl.lane.admittance.set_params(vo.m, vo.b)
                raise
            self.virtual_object = new

    def set_task_object(self, m_t=None, b_t=None, m_r=None, b_r=None) -> None:
        """Task-space object of (6)/(40), live: mass m_t [kg], damping b_t [N·s/m], inertia
        m_r [kg·m²], damping b_r [N·m·s/rad] (one number or 3 each; m > 0, b ≥ 0). Kept for
        task_space mode and applied at once when it runs."""
        with self._lock:
            vo = self.virtual_object
            changes = {k: v for k, v in dict(m_t=m_t, b_t=b_t, m_r=m_r, b_r=b_r).items()
                       if v is not None}
            new = dataclasses.replace(vo, **changes)  # GainError names the field
            if vo.space == "task":
                for sl in self.lanes:
                    sl.lane.admittance.set_params(new.m_t, new.b_t, new.m_r, new.b_r)
            self.virtual_object = new

    @staticmethod
    def _lane_p_d(lane) -> np.ndarray:
        """The servos' target: ``q_d`` of a task-space lane, the joint object's ``p_d``."""
        q_d = getattr(lane, "q_d", None)
        return np.asarray(q_d if q_d is not None else lane.admittance.p_d, dtype=float)

    # ------------------------------------------------------------------ plant, hand, env
    def set_mode(self, mode: str) -> None:
        """ "joint_space" (6-DOF, Exp. IV), "base_joint" (other joints locked, Exp. I-III)
        or "task_space" (6-DOF, the virtual object is the tool pose)."""
        if mode not in MODES:
            raise SimInputError(f"mode {mode!r} is not one of {', '.join(MODES)}")
        if mode == self.mode:
            return
        space = "task" if mode == "task_space" else "joint"
        plant_mode = "base_joint" if mode == "base_joint" else "joint_space"
        if self.preset.plant.get("mode", "joint_space") == plant_mode:  # only the space changes
            with self._lock:
                old_vo = self.virtual_object
                self.virtual_object = dataclasses.replace(old_vo, space=space)
            try:
                self._rebuild()
            except Exception:
                with self._lock:
                    self.virtual_object = old_vo
                raise
            return
        shipped = self._mode_preset(plant_mode)
        if shipped is not None:  # the shipped setup of that mode, same schemes and lanes
            vo = dataclasses.replace(shipped.virtual_object, space=space, **{
                k: getattr(self.virtual_object, k)
                for k in ("m_t", "b_t", "m_r", "b_r", "grasp_offset")})
            shipped = dataclasses.replace(
                shipped, variant=self.variant, compare=tuple(self.compare_variants),
                virtual_object=vo,
            )
            self.apply_preset(shipped, compare=self.compare)
            return
        preset = dataclasses.replace(self.preset, plant={**self.preset.plant, "mode": plant_mode})
        with self._lock:
            old_gains, old_vo = self.gains, self.virtual_object
            # per-joint arrays do not fit the other mode: keep the first joint's values
            self.gains = self._expand_gains(old_gains, 1)
            self.virtual_object = dataclasses.replace(
                old_vo, m=float(np.ravel(old_vo.m)[0]), b=float(np.ravel(old_vo.b)[0]),
                space=space,
                v_max=None if old_vo.v_max is None else float(np.ravel(old_vo.v_max)[0]),
            )
        try:
            self._rebuild(preset)
        except Exception:
            with self._lock:
                self.gains, self.virtual_object = old_gains, old_vo
            raise

    #: Shipped presets that set each mode up (gains in that mode's units, environment).
    MODE_PRESETS = {"joint_space": "default", "base_joint": "arm-base-joint"}

    def _mode_preset(self, mode: str) -> Preset | None:
        """The shipped preset for ``mode`` if it exists, fitted to the current robot."""
        from app.io.presets import for_robot, list_presets, load_preset

        name = self.MODE_PRESETS.get(mode)
        if name not in list_presets():
            return None
        p = load_preset(name)
        if p.plant.get("kind") != "arm" or p.plant.get("mode", "joint_space") != mode:
            return None
        return for_robot(p, self.preset.plant.get("robot", "ur5"))

    @staticmethod
    def _expand_gains(g: Gains, dof: int) -> Gains:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", GainWarning)
            return Gains(**{n: float(np.ravel(getattr(g, n))[0]) for n in GAIN_FIELDS})

    def _validated(self, section: str, values: dict) -> Preset:
        """The preset with ``section`` replaced, validated through the preset loader."""
        from app.io.presets import preset_from_dict

        with self._lock:
            data = dataclasses.replace(
                self.preset,
                gains=self.gains,
                virtual_object=self.virtual_object,
                scenario=self.scenario,
            ).to_dict()
        data[section] = values
        try:
            return preset_from_dict(data, source=section)
        except PresetError as exc:
            raise SimInputError(str(exc).removeprefix(f"{section}: ")) from None

    def set_hand(self, **values) -> None:
        """Hand spring-damper: ``stiffness`` [N/m], ``damping`` [N·s/m], ``max_force`` [N]."""
        preset = self._validated("hand", {**self.preset.hand, **values})
        with self._lock:
            if self._swap_hand(preset):
                self.preset = dataclasses.replace(self.preset, hand=preset.hand)
                return
        self._rebuild(preset)

    def _swap_hand(self, preset: Preset) -> bool:
        """Change each plant's hand law in place (keeps the motion going)."""
        if not all(callable(getattr(sl.plant, "set_hand", None)) for sl in self.lanes):
            return False
        from plants.hand import HandParams

        hp = HandParams(**preset.hand)
        for sl in self.lanes:
            sl.plant.set_hand(hp.stiffness, hp.damping, hp.max_force)
        return True

    def set_environment(self, **values) -> None:
        """Environment: ``kind`` ("none" | "wall" | "pole") and that kind's parameters."""
        env = dict(self.preset.environment)
        if "kind" in values and values["kind"] != env.get("kind"):
            env = {"kind": values["kind"]}
        env.update(values)
        preset = self._validated("environment", env)
        with self._lock:
            if self._swap_environment(preset):
                self.preset = dataclasses.replace(self.preset, environment=preset.environment)
                return
        self._rebuild(preset)

    def _swap_environment(self, preset: Preset) -> bool:
        from app.io.presets import build_environment

        if not all(hasattr(sl.plant, "environment") for sl in self.lanes):
            return False
        for sl in self.lanes:
            sl.plant.environment = build_environment(preset)
        return True

    @property
    def ground(self) -> bool:
        """The floor contact (``[plant] ground``, on by default for an arm)."""
        return bool(self.preset.plant.get("ground", True))

    @property
    def ground_height(self) -> float:
        """The floor's height [m]."""
        return float(self.preset.plant.get("ground_height", 0.0))

    def set_ground(self, on: bool) -> None:
        """Switch the floor contact of every arm on or off, live (the arm keeps moving)."""
        on = bool(on)
        with self._lock:
            for sl in self.lanes:
                set_ground = getattr(sl.plant, "set_ground", None)
                if set_ground is None:
                    raise SimInputError("this plant has no ground contact")
                set_ground(on)
            self.preset = dataclasses.replace(self.preset, plant={**self.preset.plant,
                                                                  "ground": on})

    @property
    def environment(self) -> dict:
        """The environment section (kind and parameters)."""
        return dict(self.preset.environment)

    @property
    def hand(self) -> dict:
        """The hand section (stiffness, damping, max_force)."""
        return dict(self.preset.hand)

    def set_scenario(self, kind: str | None = None, **values) -> None:
        """Scenario: ``kind`` and fields of :class:`app.io.presets.Scenario` (f_d schedule,
        scripted hand motion); restarts the lanes from rest so the script starts at t = 0."""
        changes = dict(values)
        if kind is not None:
            changes["kind"] = kind
        try:
            scenario = dataclasses.replace(self.scenario, **changes)
        except (TypeError, ValueError) as exc:
            raise SimInputError(f"scenario: {exc}") from None
        with self._lock:
            self.scenario = scenario
            self._hand_displacement = None  # a new scenario starts with the hand let go
            schedule = scenario.f_d_schedule()
            for sl in self.lanes:
                sl.lane.f_d = schedule
            self._reset_locked()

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
            motion = self._motion = (sc, _make_motion(sc))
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
        sl.diverged, sl.reason = False, ""
        sl.history = History(sl.history.capacity, plant.dof)
        sl.logged = 0
        d = (
            self._script_displacement(self.t)
            if self.scenario.hand_motion != "none"
            else self._hand_displacement
        )
        plant.hand_target = None if d is None else sl.home_tool + d

    # ------------------------------------------------------------------ reading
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
                        "q_d": self._ghost(plant, q, self._lane_p_d(sl.lane)),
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


__all__ = [
    "DEFAULT_COMPARE",
    "History",
    "SimConfig",
    "SimEvent",
    "SimInputError",
    "SimLane",
    "Simulation",
    "Scenario",
    "default_preset",
]
