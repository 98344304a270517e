"""Bench section: the batched 1-DOF closed loop (:mod:`app.run.batch1dof`) at 4096 lanes.

The whole closed loop per lane-step (virtual object (40), servo (36) or (7), the joint (5)
with friction by relation (4), the environment, the sensor), recording f and τ as the
stability map does, numba ``prange`` over the lanes. Experiment I's scenario on the pole
and on the rubber, every lane with its own K (a sweep). Wall time, best of the rounds: the
kernel runs on every core, so thread CPU time would undercount it; the note gives the CPU
time of the process too (all threads), i.e. the rate per core.
"""

from __future__ import annotations

import math
import os
import time

import numpy as np

from app.bench.runner import BenchContext, Row, register
from app.experiments import common
from app.run import batch1dof

LANES = 4096
MIN_LANE_STEPS = 2e7


def _batch(env_kind: str, lanes: int, duration: float):

    env = common.make_environment(env_kind)
    p0 = common.contact_position(env, 1.0)
    schedule = common.SquareSchedule()
    distinct = 64  # distinct parameter sets, tiled to `lanes` rows (packing is not timed)
    gains = common.PAPER_GAINS
    built = [common.make_lane("psmc2+aff", gains.replace(K=3e4 + 1e3 * i), env,
                              common.VIRTUAL_OBJECT[env_kind], p0, schedule)
             for i in range(distinct)]
    b = batch1dof.pack(built, duration)
    reps = math.ceil(lanes / distinct)
    return batch1dof.Batch(
        C=np.tile(b.C, (reps, 1))[:lanes], S=np.tile(b.S, (reps, 1))[:lanes], fd=b.fd,
        fd_row=np.tile(b.fd_row, reps)[:lanes], hoff=b.hoff,
        h_row=np.tile(b.h_row, reps)[:lanes], noise=b.noise,
        z_row=np.tile(b.z_row, reps)[:lanes], names=b.names * reps, F=np.tile(b.F, reps)[:lanes])


@register
def many_lanes_section(ctx: BenchContext) -> list[Row]:
    """Lane-steps per second of the batched closed loop, 4096 lanes, pole and rubber."""

    sec = f"batched 1-DOF closed loop, {LANES} lanes (app.run.batch1dof)"
    batch1dof.warm_up()
    # Not shortened by --quick: a 400-sample call lasts 20-100 ms, short enough for one
    # scheduler hiccup on a 2-core machine to halve the figure (seen: rubber 1.2e7 in one
    # quick run, 4.1e7 in the next). 2000 samples and at least 3 rounds cost under a second.
    samples = max(2, int(2000 * ctx.scale))
    rows = []
    for env_kind in ("pole", "rubber"):
        template = _batch(env_kind, LANES, samples * 1e-3)
        best_wall, best_cpu = math.inf, math.inf
        for _ in range(max(3, ctx.repeats)):
            b = batch1dof.Batch(**{k: (v.copy() if isinstance(v, np.ndarray) else v)
                                   for k, v in vars(template).items()})
            w0, c0 = time.perf_counter(), time.process_time()
            sig, end = batch1dof.run_batch(b, ("f", "tau"), parallel=True)
            best_cpu = min(best_cpu, time.process_time() - c0)
            best_wall = min(best_wall, time.perf_counter() - w0)
        steps = LANES * samples
        rate = steps / best_wall
        ok = rate >= MIN_LANE_STEPS
        contact = float(np.mean(sig["f"][:, -1] < 0.0))
        ctx.figures[f"batch1dof.{env_kind}.lane_steps_per_s"] = rate
        rows.append(Row(
            sec, f"psmc2+aff, Exp I on the {env_kind}, records f τ", rate, "lane-steps/s",
            target=f">= {MIN_LANE_STEPS:.0e}", status="PASS" if ok else "MISS",
            note=(f"{samples} samples; wall {best_wall * 1e3:.0f} ms on {os.cpu_count()} "
                  f"cores, CPU {steps / best_cpu:.3g} lane-steps/s per core; "
                  f"{int(np.sum(end < samples))} diverged, {contact:.0%} in contact at the end")))
    return rows
