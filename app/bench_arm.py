"""Arm section of ``psmc-tuner bench`` (issue 3 §6), registered with :func:`app.bench.register`.

Rows, in one run (CPU time of the bench thread, best of interleaved rounds):

* one bare ``pinocchio.aba`` call on the UR5;
* one full closed-loop arm step (PSMC2+AFF servo + admittance + dynamics + friction +
  hand + sensor) in the middle of Experiment IV's circle, where torques saturate, and its
  ratio to aba (target ≤ 8×);
* the same step through the generic :class:`app.loop.Lane` (``controllers`` servo and
  admittance objects), for comparison with :class:`app.arm_lanes.ArmLane`'s fused kernel;
* the real-time factor of three lanes (PSMC2+AFF, PSMC+AFF, SPID+AFF) stepped together by
  :func:`app.arm_lanes.run_arm` with recording (target ≥ 10×).
"""

from __future__ import annotations

import time
import warnings

import numpy as np

from app.bench import BenchContext, Row, register

ABA_RATIO_MAX = 8.0
REALTIME_MIN = 10.0
SECTION = "arm (UR5, issue 3 §6)"


def _exp4_lanes(variants):
    from app.experiments.exp4 import exp4_setup

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # Table I's J > H²/4
        setup = exp4_setup()
        return setup, setup.lanes(variants)


@register
def arm_section(ctx: BenchContext) -> list[Row]:
    """aba, the closed-loop arm step (fused and generic), 3-lane real-time factor."""
    import pinocchio as pin

    from app.arm_lanes import run_arm
    from app.loop import Lane

    setup, (lane, generic) = _exp4_lanes(("psmc2+aff", "psmc2+aff"))
    circle = setup.circle
    arm = lane.plant
    model, data = arm.model, arm.model.createData()
    q, v, zero = arm.q.copy(), np.full(arm.nv, 0.1), np.zeros(arm.nv)

    def aba(n):
        for _ in range(n):
            pin.aba(model, data, q, v, zero)

    warm = max(10, int(2500 * min(1.0, ctx.scale)))  # into the circle: torques saturate
    for ln in (lane, generic):
        ln.reset()
        for k in range(warm):
            ln.plant.hand_target = circle.target(k * 1e-3)
            ln.step(k * 1e-3)
    target = circle.target(warm * 1e-3)
    lane.plant.hand_target = generic.plant.hand_target = target
    t_now = warm * 1e-3

    def fused(n, lane=lane):
        step = lane.step
        for _ in range(n):
            step(t_now)

    plain_lane = Lane(generic.name, generic.servo, generic.admittance, generic.plant,
                      generic.f_d)

    def plain(n, lane=plain_lane):  # app.loop.Lane.step: servo.step + Admittance.step
        step = lane.step
        for _ in range(n):
            step(t_now)

    n = ctx.steps(3000)
    per = ctx.per_step_many({"aba": aba, "fused": fused, "plain": plain}, n)
    ratio = per["fused"] / per["aba"]
    ctx.figures["arm.aba_s"] = per["aba"]
    ctx.figures["arm.step_s"] = per["fused"]

    seconds = max(0.02, (1.0 if ctx.quick else 3.0) * min(1.0, ctx.scale))
    _, lanes3 = _exp4_lanes(("psmc2+aff", "psmc+aff", "spid+aff"))
    best = float("inf")
    for _ in range(max(1, min(ctx.repeats, 3))):
        c0 = time.thread_time()
        run_arm(lanes3, seconds, 1e-3, hand_motion=circle)
        best = min(best, time.thread_time() - c0)
    rtf = seconds / best
    ctx.figures["arm.realtime_3_lanes"] = rtf
    return [
        Row(SECTION, "bare pinocchio.aba", per["aba"] * 1e6, "µs/call"),
        Row(SECTION, "closed-loop step (fused kernel)", per["fused"] * 1e6, "µs/step",
            None, f"<= {ABA_RATIO_MAX:g}x aba", "PASS" if ratio <= ABA_RATIO_MAX else "MISS",
            f"{ratio:.1f}x aba"),
        Row(SECTION, "closed-loop step (app.loop.Lane)", per["plain"] * 1e6, "µs/step",
            None, "", "", f"{per['plain'] / per['aba']:.1f}x aba"),
        Row(SECTION, "3 lanes, run_arm, real-time factor", rtf, "x real time", None,
            f">= {REALTIME_MIN:g}x", "PASS" if rtf >= REALTIME_MIN else "MISS",
            f"{seconds:g} s simulated"),
    ]
