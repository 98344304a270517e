"""The web app's lanes: how the simulation runs (:class:`SimConfig`), one lane of the scene
(:class:`SimLane`), the default preset, and the pieces a lane is built from (the lane factory,
a scenario's scripted hand motion, a lane's servo target)."""

from __future__ import annotations

import dataclasses
from typing import Callable, Sequence

import numpy as np

from app.io.presets import Preset, Scenario, build_lanes, list_presets, load_preset
from app.run.loop import Lane
from app.sim.history import History
from plants.hand import BackAndForth, Circle
from plants.validate import check_fields, check_number, positive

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

    speed: float = positive(1.0)
    history_seconds: float = positive(10.0)
    lane_spacing: float = positive(1.25)
    block_steps: int = 10
    rerun_block_seconds: float = positive(0.1)

    def __post_init__(self) -> None:
        check_fields(self, ValueError)
        check_number("block_steps", self.block_steps, strict=True)  # > 0, kept as given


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
    if "default" in list_presets():
        return load_preset("default")
    return Preset(
        name="default",
        description="UR5, joint-space admittance, PSMC2+AFF",
        plant={"kind": "arm", "robot": "ur5", "mode": "joint_space"},
        environment={"kind": "none"},
    )


def default_lane_factory(preset: Preset, variants: Sequence[str]) -> list:
    """The lanes of ``preset`` for ``variants`` (:func:`app.io.presets.build_lanes`)."""
    return build_lanes(preset, variants)


def scripted_motion(sc: Scenario):
    """The scripted hand motion of a scenario as ``(kind, motion, unit axis)``."""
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


def lane_target(lane) -> np.ndarray:
    """The servos' target: ``q_d`` of a task-space lane, the joint object's ``p_d``."""
    q_d = getattr(lane, "q_d", None)
    return np.asarray(q_d if q_d is not None else lane.admittance.p_d, dtype=float)
