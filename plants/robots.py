"""Loading the robots that :class:`plants.arm.Arm` simulates (pinocchio models).

``load_robot(name)`` returns ``(model, visual_model, q_ref)`` for an example-robot-data
name; the tables below give the robots' default configuration, tool frame and locked
joints.
"""

from __future__ import annotations

import functools

import numpy as np
import pinocchio as pin

#: Default configurations [rad] (tool in front of the robot, wrist down, far from
#: singularities). Robots not listed use the robot's reference ``q0``.
DEFAULT_Q0 = {
    "ur5": (0.0, -1.2, 1.6, -1.97, -1.57, 0.0),
    "ur10": (0.0, -1.2, 1.6, -1.97, -1.57, 0.0),
    "ur3": (0.0, -1.2, 1.6, -1.97, -1.57, 0.0),
}
#: Tool frame by robot; otherwise the last frame of the (reduced) model.
TOOL_FRAMES = {"ur5": "tool0", "ur10": "tool0", "ur3": "tool0", "panda": "panda_hand_tcp"}
#: Joints held in place by :func:`load_robot` (the panda's fingers).
LOCKED_JOINTS = {"panda": ("panda_finger_joint1", "panda_finger_joint2")}


class ArmParamError(ValueError):
    """An arm parameter is out of its allowed range (the message names the field)."""


def load_robot(name: str):
    """Load ``name`` from example-robot-data; return ``(model, visual_model, q_ref)``.

    Joints of :data:`LOCKED_JOINTS` are removed with ``pinocchio.buildReducedModel`` at
    the robot's reference configuration (the panda's fingers are locked this way).
    Parsing is cached; every call returns fresh copies, so arms never share a model.

    Raises:
        ArmParamError: the robot is unknown, or not a fixed-base arm with 1-DOF joints.
    """
    model, visual, q_ref = _load_robot_cached(name)
    return pin.Model(model), visual.copy(), q_ref.copy()


@functools.lru_cache(maxsize=8)
def _load_robot_cached(name: str):
    import example_robot_data as erd

    try:
        robot = erd.load(name)
    except Exception as exc:  # noqa: BLE001 - the loader raises several types
        raise ArmParamError(
            f"robot = {name!r} cannot be loaded from example-robot-data ({exc})"
        ) from None
    model, visual = robot.model, robot.visual_model
    q_ref = np.array(robot.q0, dtype=float) if robot.q0 is not None else pin.neutral(model)
    lock = [model.getJointId(j) for j in LOCKED_JOINTS.get(name, ()) if model.existJointName(j)]
    if lock:
        model, (visual,) = pin.buildReducedModel(model, [visual], lock, q_ref)
        keep = [
            i for i in range(robot.model.nq) if not any(robot.model.idx_qs[j] == i for j in lock)
        ]
        q_ref = q_ref[keep]
    if model.nq != model.nv or model.joints[1].shortname() in ("JointModelFreeFlyer",):
        raise ArmParamError(f"robot = {name!r} is not a fixed-base arm with 1-DOF joints")
    return model, visual, q_ref
