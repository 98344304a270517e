"""Building what a preset describes: its plant and environment, one lane per variant, the
start state and the scripted hand.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from app.io.preset_fields import ENV_KINDS, PLANT_KINDS, PresetError, _instantiate, _load_class
from app.io.preset_schema import Preset
from app.run.loop import Lane
from controllers import LABELS, Admittance, make_controller
from plants.contact import RubberSheet, Wall
from plants.hand import BackAndForth, Circle, HandParams, SpringHand, SpringHand1D
from plants.joint1dof import Joint1DOF
from plants.sensor import ForceSensor, SensorParams


def build_environment(preset: Preset):
    """The contact environment object of the preset."""
    env = dict(preset.environment)
    kind = env.pop("kind")
    cls = _load_class(ENV_KINDS[preset.plant["kind"]][kind])
    return _instantiate(cls, env)


def build_plant(preset: Preset):
    """The plant of the preset, with its environment, hand and sensor (not yet reset)."""
    params = dict(preset.plant)
    kind = params.pop("kind")
    cls = _load_class(PLANT_KINDS[kind])
    plant_params = _instantiate(cls, params)
    sensor = ForceSensor(_instantiate(SensorParams, preset.sensor), preset.dt)
    hand_params = _instantiate(HandParams, preset.hand)
    environment = build_environment(preset)
    if kind == "joint1dof":
        return Joint1DOF(
            plant_params,
            environment=environment,
            sensor=sensor,
            hand=SpringHand1D(hand_params),
            dt=preset.dt,
        )
    from plants.arm import Arm

    return Arm(
        plant_params,
        dt=preset.dt,
        environment=environment,
        hand=SpringHand(hand_params),
        sensor=sensor,
    )


def build_lanes(preset: Preset, variants=None, dt: float | None = None):
    """One :class:`app.run.loop.Lane` per variant (default: the preset's ``compare`` list).

    Every lane gets its own plant, servo and virtual object, all with the preset's values.
    """
    if dt is not None and dt != preset.dt:
        preset = preset.replace(dt=dt)
    variants = tuple(variants) if variants is not None else preset.compare
    lanes = []
    for variant in variants:
        plant = build_plant(preset)
        place_at_start(preset, plant)
        dof = plant.dof
        servo = make_controller(variant, preset.gains, preset.dt, dof, retune=preset.retune)
        if preset.virtual_object.space == "task":
            lanes.append(_task_lane(preset, variant, servo, plant))
            continue
        adm = Admittance(preset.virtual_object.m, preset.virtual_object.b, preset.dt, dof)
        lane_cls = Lane
        if preset.plant["kind"] == "arm":
            from app.run.arm_lanes import ArmLane as lane_cls  # fused joint-space kernel, same laws
        lane = lane_cls(LABELS[variant], servo, adm, plant, preset.scenario.f_d_schedule())
        if preset.plant["kind"] == "arm":
            lane.urdf_limits = preset.virtual_object.limits == "urdf"
            lane.v_max = preset.virtual_object.v_max
        lanes.append(lane)
    return lanes


def _task_lane(preset: Preset, variant: str, servo, plant):
    """A :class:`app.run.task_space.TaskSpaceLane` for ``virtual_object.space = "task"``."""
    from app.run.task_ik import DifferentialIK
    from app.run.task_space import TaskSpaceLane, warm_task_kernels

    obj = preset.virtual_object.task_object
    if getattr(plant, "backend", None) == "numba":
        warm_task_kernels()
    ik = DifferentialIK(plant.model, plant.tool_frame_id, preset.dt)
    return TaskSpaceLane(LABELS[variant], servo, obj.admittance(preset.dt), plant,
                         preset.scenario.f_d_schedule(), ik=ik, grasp_offset=obj.grasp_offset)


def start_position(preset: Preset, environment) -> float:
    """Where a 1-DOF robot starts [m]: ``start_gap`` off the surface, or at rest pressing
    it with ``start_force`` (0: just touching). Free space: 0."""
    sc = preset.scenario
    if isinstance(environment, Wall):
        if sc.start_gap > 0:
            return environment.surface + sc.start_gap
        return environment.surface - sc.start_force / environment.stiffness
    if isinstance(environment, RubberSheet):
        if sc.start_gap > 0:
            return environment.surface + sc.start_gap
        return environment.surface - environment.indentation_for(sc.start_force)
    return 0.0


def place_at_start(preset: Preset, plant) -> None:
    """Reset ``plant`` at rest at the scenario's start state."""
    if preset.plant["kind"] == "joint1dof":
        plant.reset(start_position(preset, plant.environment))
    else:
        plant.reset()


def hand_motion(preset: Preset, plant):
    """The scripted hand of the scenario for ``plant`` (an object with ``target(t)``), or None.

    The motion is centred on where the plant's tool starts, so each lane's hand moves
    relative to its own robot.
    """
    sc = preset.scenario
    if sc.hand_motion == "none":
        return None
    if preset.plant["kind"] == "joint1dof":
        if sc.hand_motion != "back_and_forth":
            raise PresetError("scenario.hand_motion = 'circle' needs an arm plant")
        return BackAndForth(
            sc.hand_amplitude,
            sc.hand_frequency,
            sc.hand_fade_in,
            center=float(plant.position_scalar()),
        )
    home = np.asarray(plant.tool_position(), dtype=float).copy()
    if sc.hand_motion == "circle":
        period = 1.0 / sc.hand_frequency if sc.hand_frequency > 0 else 1e9
        return Circle(
            center=tuple(home),
            radius=sc.hand_amplitude,
            period=period,
            normal=sc.hand_normal,
            fade_in=sc.hand_fade_in,
        )
    return _Line(
        home,
        np.asarray(sc.hand_axis) / np.linalg.norm(sc.hand_axis),
        BackAndForth(sc.hand_amplitude, sc.hand_frequency, sc.hand_fade_in),
    )


class _Line:
    """A 1-D motion along ``axis`` through ``home`` (back and forth for an arm's hand)."""

    def __init__(self, home: np.ndarray, axis: np.ndarray, motion) -> None:
        self.home, self.axis, self.motion = home, axis, motion

    def target(self, t: float) -> np.ndarray:
        return self.home + self.axis * self.motion.target(t)


def scenario_driver(preset: Preset, lanes) -> Callable[[float, int], None] | None:
    """``before_step(t, k)`` for :func:`app.run.loop.run` that moves every lane's scripted hand."""
    motions = [(lane.plant, hand_motion(preset, lane.plant)) for lane in lanes]
    motions = [(plant, m) for plant, m in motions if m is not None]
    if not motions:
        return None

    def before_step(t: float, k: int) -> None:
        for plant, motion in motions:
            plant.hand_target = motion.target(t)

    return before_step
