"""Arm section of ``psmc-tuner bench`` (issue 3 §6), registered with :func:`app.bench.register`.

Rows, in one run (CPU time of the bench thread, best of interleaved rounds; the machine is
shared, so wall time would mostly measure the other processes):

* one bare ``pinocchio.aba`` call on the UR5;
* one full closed-loop arm step (PSMC2+AFF servo + admittance + dynamics + implicit
  coupled Coulomb friction + hand + sensor) in the middle of Experiment IV's circle, where
  torques saturate, and its ratio to aba (target ≤ 3×, issue 11); then its breakdown: the two
  pinocchio calls of a step (``crba`` and ``nonLinearEffects`` on the dynamics model), the
  one numba kernel (:func:`app.run.joint_servo_kernel.lane_sample`: servo, admittance, friction,
  integration, tool kinematics, hand, contact; dispatch included) and the rest, the Python
  glue (the difference);
* the same step on the numpy reference backend and through the generic
  :class:`app.run.loop.Lane` (``controllers`` servo and admittance objects), for comparison;
* the real-time factor of three lanes (PSMC2+AFF, PSMC+AFF, SPID+AFF) stepped together by
  :func:`app.run.arm_lanes.run_arm` with recording (target ≥ 10×);
* the numba compile time in a fresh process: cold (empty cache; full runs only) and warm
  (from numba's on-disk cache), CPU seconds of :func:`app.run.joint_servo_kernel.warm_up`, and the
  process's time to import :mod:`plants.arm` and build the first :class:`~plants.arm.Arm`.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
import warnings

import numpy as np

from app.bench.arm_loops import aba_loop, step_loop, warm_on_circle
from app.bench.runner import BenchContext, Row, register
from app.run.loop import Lane

ABA_RATIO_MAX = 3.0  # issue 11 (was 8x in issue 3)
REALTIME_MIN = 10.0
SECTION = "arm (UR5, issue 3 §6)"

_COMPILE_PROBE = """
import json, time
w0, c0 = time.perf_counter(), time.process_time()
from app.run import joint_servo_kernel
w1, c1 = time.perf_counter(), time.process_time()
joint_servo_kernel.warm_up()
w2, c2 = time.perf_counter(), time.process_time()
from plants.arm import Arm
Arm()
w3, c3 = time.perf_counter(), time.process_time()
print(json.dumps({"compile_cpu": c2 - c1, "compile_wall": w2 - w1, "first_arm_cpu": c3 - c0,
                  "first_arm_wall": w3 - w0, "available": joint_servo_kernel.AVAILABLE}))
"""


def _exp4_lanes(variants, backend=None):
    from app.experiments.exp4 import exp4_setup

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # Table I's J > H²/4
        setup = exp4_setup()
        lanes = setup.lanes(variants)
    if backend is not None:
        from app.run.arm_lanes import ArmLane
        from plants.arm import Arm

        out = []
        for ln in lanes:
            a = ln.plant
            arm = Arm(a.params, dt=a.dt, environment=a.environment, hand=a.hand,
                      sensor=a.sensor, backend=backend)
            out.append(ArmLane(ln.name, ln.servo, ln.admittance, arm, ln.f_d))
        lanes = out
    return setup, lanes


def compile_times(cold: bool) -> dict:
    """Run :data:`_COMPILE_PROBE` in fresh processes: with ``cold``, first with a private,
    empty numba cache directory, then from the cache it left; else once, from the project's
    cache (warm)."""
    out = {}
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    with tempfile.TemporaryDirectory(prefix="psmc-numba-") as cache:
        # warm only: the project's own cache (filled by this process's first Arm)
        env = dict(os.environ, NUMBA_CACHE_DIR=cache) if cold else dict(os.environ)
        for name in ["cold", "warm"] if cold else ["warm"]:
            res = subprocess.run([sys.executable, "-c", _COMPILE_PROBE], cwd=root, env=env,
                                 capture_output=True, text=True, timeout=600)
            if res.returncode != 0:
                raise RuntimeError(res.stderr.strip().splitlines()[-1])
            out[name] = json.loads(res.stdout.strip().splitlines()[-1])
    return out


@register
def arm_section(ctx: BenchContext) -> list[Row]:
    """aba, the closed-loop arm step and its breakdown, 3-lane real-time factor, compile."""
    import pinocchio as pin

    from app.run import joint_servo_kernel
    from app.run.arm_lanes import run_arm

    setup, (lane, generic) = _exp4_lanes(("psmc2+aff", "psmc2+aff"))
    _, (lane_np,) = _exp4_lanes(("psmc2+aff",), backend="numpy")
    circle = setup.circle
    arm = lane.plant
    aba = aba_loop(arm)
    warm = max(10, int(2500 * min(1.0, ctx.scale)))  # into the circle: torques saturate
    t_now = warm_on_circle((lane, generic, lane_np), circle, warm)
    target = circle.target(t_now)
    fused = step_loop(lane, t_now)
    numpy_backend = step_loop(lane_np, t_now)
    # app.run.loop.Lane.step: servo.step + Admittance.step
    plain = step_loop(Lane(generic.name, generic.servo, generic.admittance, generic.plant,
                           generic.f_d), t_now)

    # the breakdown, on a copy of the fused lane's state (the lane itself is not disturbed)
    dyn, dd = arm.dyn_model, arm.dyn_data
    X = arm.buffers.X.copy()
    q0, v0 = X[0].copy(), X[1].copy()

    def pinocchio_calls(n):
        for _ in range(n):
            pin.crba(dyn, dd, q0)
            pin.nonLinearEffects(dyn, dd, q0, v0)

    M = pin.crba(dyn, dd, q0)
    nle = pin.nonLinearEffects(dyn, dd, q0, v0)
    tgt = np.ascontiguousarray(target, dtype=float)
    KIN = arm.buffers.KIN
    # the lane's two buffers (control C, plant A), copied: what ArmLane.step passes
    C = lane.kernel.C.copy()
    A = lane.A.copy() if getattr(lane, "A", None) is not None else None

    def kernels(n):
        step = joint_servo_kernel.lane_sample
        dof = arm.dof
        for _ in range(n):
            out = np.empty((8, dof))
            step(C, A, M, nle, tgt, True, out)

    n = ctx.steps(3000)
    loops = {"aba": aba, "fused": fused, "pin": pinocchio_calls, "kernels": kernels,
             "numpy": numpy_backend, "plain": plain}
    if arm.backend != "numba" or KIN is None or A is None:
        for name in ("pin", "kernels"):
            loops.pop(name)
    per = ctx.per_step_many(loops, n)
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

    def us(s):
        return s * 1e6

    rows = [
        Row(SECTION, "bare pinocchio.aba", us(per["aba"]), "µs/call"),
        Row(SECTION, f"closed-loop step ({arm.backend} kernel)", us(per["fused"]), "µs/step",
            None, f"<= {ABA_RATIO_MAX:g}x aba", "PASS" if ratio <= ABA_RATIO_MAX else "MISS",
            f"{ratio:.1f}x aba"),
    ]
    if "pin" in per:
        glue = per["fused"] - per["pin"] - per["kernels"]
        rows += [
            Row(SECTION, "  of which: 2 pinocchio calls", us(per["pin"]), "µs/step", None, "",
                "", f"{per['pin'] / per['aba']:.1f}x aba; crba + nonLinearEffects"),
            Row(SECTION, "  of which: 1 numba kernel", us(per["kernels"]), "µs/step", None,
                "", "", "lane_sample on the lane's buffers, dispatch + its output array"),
            Row(SECTION, "  of which: Python glue", us(glue), "µs/step", None, "", "",
                "the rest: ArmLane.step's checks, KernelSample"),
        ]
    rows += [
        Row(SECTION, "closed-loop step (numpy backend)", us(per["numpy"]), "µs/step",
            None, "", "", f"{per['numpy'] / per['aba']:.1f}x aba (fallback without numba)"),
        Row(SECTION, "closed-loop step (app.run.loop.Lane)", us(per["plain"]), "µs/step",
            None, "", "", f"{per['plain'] / per['aba']:.1f}x aba"),
        Row(SECTION, "3 lanes, run_arm, real-time factor", rtf, "x real time", None,
            f">= {REALTIME_MIN:g}x", "PASS" if rtf >= REALTIME_MIN else "MISS",
            f"{seconds:g} s simulated"),
    ]
    if joint_servo_kernel.AVAILABLE:
        try:
            ct = compile_times(cold=not ctx.quick)
        except (OSError, RuntimeError, subprocess.SubprocessError, ValueError) as exc:
            rows.append(Row(SECTION, "numba compile", None, "", status="n/a", note=str(exc)))
        else:
            if "cold" in ct:
                c = ct["cold"]
                ctx.figures["arm.compile_cold_s"] = c["compile_cpu"]
                rows.append(Row(SECTION, "numba compile, cold (empty cache)", c["compile_cpu"],
                                "s CPU", None, "", "",
                                f"{c['compile_wall']:.1f} s wall; import + first Arm "
                                f"{c['first_arm_cpu']:.1f} s CPU"))
            c = ct["warm"]
            ctx.figures["arm.compile_warm_s"] = c["compile_cpu"]
            rows.append(Row(SECTION, "numba load, warm (from cache)", c["compile_cpu"], "s CPU",
                            None, "", "", f"{c['compile_wall']:.2f} s wall; import + first Arm "
                            f"{c['first_arm_cpu']:.1f} s CPU"))
    return rows
