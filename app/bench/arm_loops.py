"""What the arm and task-space bench sections time the same way: one bare ``pinocchio.aba``,
a lane's closed-loop step at a fixed time, and the warm-up into Experiment IV's circle."""

from __future__ import annotations

from typing import Callable, Sequence

import numpy as np

DT = 1e-3


def warm_on_circle(lanes: Sequence, circle, samples: int) -> float:
    """Reset each lane and step it ``samples`` samples with the hand on ``circle`` (where the
    torques saturate), then hold the hand at the circle's next point; returns that time."""
    for ln in lanes:
        ln.reset()
        for k in range(samples):
            ln.plant.hand_target = circle.target(k * DT)
            ln.step(k * DT)
        ln.plant.hand_target = circle.target(samples * DT)
    return samples * DT


def step_loop(lane, t: float) -> Callable[[int], None]:
    """``loop(n)``: ``n`` closed-loop steps of ``lane`` at time ``t``."""

    def loop(n: int) -> None:
        step = lane.step
        for _ in range(n):
            step(t)

    return loop


def aba_loop(arm) -> Callable[[int], None]:
    """``loop(n)``: ``n`` bare ``pinocchio.aba`` calls on ``arm``'s model at its current q,
    v = 0.1 rad/s on every joint, zero torque."""
    import pinocchio as pin

    model, data = arm.model, arm.model.createData()
    q, v, zero = arm.q.copy(), np.full(arm.nv, 0.1), np.zeros(arm.nv)

    def loop(n: int) -> None:
        for _ in range(n):
            pin.aba(model, data, q, v, zero)

    return loop
