"""Helpers the closed-loop tests share: Experiment I's 1-DOF lanes (:func:`exp1_lanes`), the
bit-for-bit comparison of two runs' traces (:func:`assert_same_traces`), the joint-space arm
lane twinned with a plain :class:`app.run.loop.Lane` (:func:`kernel_and_plain_lanes`,
:func:`run_dragged`), and a result's JSON without what differs by design between two runs
(:func:`json_without_run_details`)."""

from __future__ import annotations

import json

import numpy as np

from app.experiments.common import (
    PAPER_GAINS,
    VIRTUAL_OBJECT,
    ConstantSchedule,
    SquareSchedule,
    contact_position,
    make_environment,
    make_lane,
)
from app.run.arm_lanes import make_arm_lane, run_arm
from app.run.loop import Lane
from app.run.loop import run as loop_run
from controllers import VARIANTS
from plants.hand import SpringHand1D

#: The signals of a 1-DOF trace that two runs of the same lanes must give bit for bit.
SIGNALS = ("t", "p", "p_d", "tau", "f", "f_d", "sigma", "saturated")


def exp1_lanes(env_kind, hand=False, variants=VARIANTS, sensor=None, gains=PAPER_GAINS, **kw):
    """One lane a variant under Experiment I's scenario on ``env_kind`` ("pole", "rubber" or
    "free"): its virtual object, resting at the 1 N contact, the square f_d schedule (a
    constant 2 N in free space); ``hand``: a spring hand attached. ``kw`` go to make_lane."""
    env = make_environment(env_kind)
    p0 = contact_position(env, 1.0)
    vo = VIRTUAL_OBJECT.get(env_kind, (1.0, 1.0))
    f_d = SquareSchedule() if env_kind != "free" else ConstantSchedule(2.0)
    return [
        make_lane(v, gains, env, vo, p0, f_d, hand=SpringHand1D() if hand else None,
                  sensor=sensor, **kw)
        for v in variants
    ]


def assert_same_traces(a, b, extra=(), diverged_at=False) -> None:
    """The traces ``a`` and ``b`` have the same lanes, in order, and every one of
    :data:`SIGNALS` (and of the ``extra`` names in ``trace.extra``) equal to the bit;
    ``diverged_at``: both lanes also diverged at the same time (or neither did)."""
    assert [t.name for t in a] == [t.name for t in b]
    for x, y in zip(a, b):
        for s in SIGNALS:
            np.testing.assert_array_equal(getattr(x, s), getattr(y, s), err_msg=f"{x.name}.{s}")
        for s in extra:
            np.testing.assert_array_equal(x.extra[s], y.extra[s], err_msg=f"{x.name}.{s}")
        if diverged_at:
            assert x.extra.get("diverged_at") == y.extra.get("diverged_at"), x.name


class Drag:
    """The hand drags the tool point along a line (then the torques saturate)."""

    def __init__(self, x0, velocity=(0.0, 0.1, 0.05)):
        self.x0, self.vel = np.asarray(x0, float), np.asarray(velocity, float)

    def target(self, t):
        return self.x0 + self.vel * t


def kernel_and_plain_lanes(variant, gains, **kw):
    """Two arm lanes of ``variant`` with virtual object (0.5, 0.5): an ArmLane (its compiled
    servo + admittance sample) and a plain Lane on the same kind of arm, which app.run.loop.run
    steps through controllers' servo.step and Admittance.step. ``kw`` go to make_arm_lane."""
    fused = make_arm_lane(variant, gains, (0.5, 0.5), **kw)
    ref = make_arm_lane(variant, gains, (0.5, 0.5), **kw)
    return fused, Lane(ref.name, ref.servo, ref.admittance, ref.plant, ref.f_d)


def run_dragged(fused, plain, duration, velocity=(0.0, 0.1, 0.05)):
    """The traces of ``fused`` (run_arm) and ``plain`` (app.run.loop.run at 1 ms) while the hand
    drags each tool point from where ``fused``'s is at ``velocity`` [m/s]."""
    motion = Drag(fused.plant.tool_position(), velocity)
    a = run_arm([fused], duration, hand_motion=motion)[0]

    def before(t, k):
        plain.plant.hand_target = motion.target(t)

    return a, loop_run([plain], duration, 1e-3, before_step=before)[0]


def json_without_run_details(data: dict) -> str:
    """A result's JSON without what differs by design between two runs: wall time and
    executor (sorted keys)."""
    data = dict(data)
    data.pop("seconds")
    data.pop("executor")
    return json.dumps(data, sort_keys=True)
