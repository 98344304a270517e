"""``psmc-tuner bench``, the 1-DOF sections: the performance figures of issue 2 §7.

What is measured: CPU time of the bench thread (``time.thread_time``), best of a few
interleaved rounds with the garbage collector off (as :mod:`timeit` does), so a busy
machine inflates the figures less than wall time would; the load average is printed.

- **floor**: a bare plain-Python-float implementation of (36), written inline below with
  no objects (:func:`_floor_loop`). Every other per-step cost is compared with it.
- each variant through :func:`controllers.make_controller` with ``dof = 1``: ``step()``
  on arrays and ``step_scalar()`` on floats;
- the 1-DOF closed loop (sensor → admittance → servo → plant with its environment): the
  fused kernel :func:`app.run.fast1dof.run_fused` (one compiled call, all laws inlined, recording p,
  p_d, τ, f, σ as the experiments do; the row with the target), and for comparison the
  plain-float fast paths of ``plants.joint1dof`` (``position_scalar``,
  ``measured_force_scalar``, ``step_scalar``) called per sample, with a per-call breakdown;
- the batched controller: 10⁴ parameter sets (gains of shape ``(10000, 1)``) per call,
  in lane-steps per second.

Targets (2-core machine): closed loop ≤ 3× floor; batch ≥ 2·10⁷ lane-steps/s. They are
printed as PASS/MISS; the exit status is always 0 (speed is reported, never enforced).
"""

from __future__ import annotations

import math
import time
from typing import Callable, Sequence

import numpy as np

from app.bench.runner import BenchContext, Row, na_row, register
from app.experiments.common import run_1dof
from app.run.fast1dof import fused_reason, run_fused
from app.run.loop import Lane, run
from controllers import VARIANTS, Admittance, Gains, make_controller
from plants.contact import RubberSheet, Wall
from plants.joint1dof import Joint1DOF, Joint1DOFParams
from plants.sensor import ForceSensor, SensorParams

#: Targets of issue 2 §7.
CLOSED_LOOP_MAX_FLOOR_RATIO = 3.0
BATCH_MIN_LANE_STEPS = 2e7
BATCH_LANES = 10_000



# ---------------------------------------------------------------------------------------
# Inputs shared by the 1-lane sections
# ---------------------------------------------------------------------------------------

PAPER_GAINS = dict(K=60000.0, B=1000.0, L=90000.0, M=10.0, H=0.4, J=0.04, F=20.0)
DT = 1e-3


def bench_inputs(n: int) -> list[tuple[float, float]]:
    """(p_d, p) pairs: a 1 Hz motion tracked with a lag, and 5 mm steps that saturate.

    About a quarter of the samples saturate, so both branches of (36d) are timed.
    """
    t = np.arange(n) * DT
    p_d = 2e-3 * np.sin(2 * np.pi * t) + 5e-3 * (np.floor(t / 0.25) % 2)
    p = 2e-3 * np.sin(2 * np.pi * t - 0.05)
    return list(zip(p_d.tolist(), p.tolist()))


# ---------------------------------------------------------------------------------------
# The floor: (36) in plain floats, inline, no objects
# ---------------------------------------------------------------------------------------


def _floor_loop(seq: Sequence[tuple[float, float]], K, B, L, M, H, J, F, T) -> float:
    """(36a)-(36e) with (31)-(34) on plain floats; returns the last τ."""
    den = J + H * T + T * T
    D = B + K * T + L * T * T
    Cs = T * D / den
    C1 = (K * H - B + L * T * (2 * H + T)) / den + J * (B + 2 * K * T + 3 * L * T * T) / (
        T * T * den
    )
    C2 = ((K + L * T) * H - B) / den + J * (2 * B + 3 * K * T + 3 * L * T * T) / (T * T * den)
    C3 = J * D / (T * T * den)
    MT2, HT, JT2, E1, T2 = M / (T * T), H / T, J / (T * T), 2.0 * B + K * T, T * T
    a1 = a2 = a3 = 0.0
    pd1 = pd2 = seq[0][0]
    e1 = e2 = seq[0][0] - seq[0][1]
    tau = 0.0
    for p_d, p in seq:
        e = p_d - p
        tau_f = MT2 * (p_d - 2.0 * pd1 + pd2)  # (36a)
        sigma = e + HT * (e - e1) + JT2 * (e - 2.0 * e1 + e2)  # (36b)
        tau_star = tau_f + Cs * sigma + C1 * a1 - C2 * a2 + C3 * a3  # (36c)
        tau = F if tau_star > F else (-F if tau_star < -F else tau_star)  # (36d)
        a = (E1 * a1 - B * a2 + T2 * (tau - tau_f)) / D  # (36e)
        a3, a2, a1 = a2, a1, a
        pd2, pd1 = pd1, p_d
        e2, e1 = e1, e
    return tau


@register
def controller_section(ctx: BenchContext) -> list[Row]:
    """Floor, then every variant with dof = 1 through make_controller."""
    sec = "servo, 1 lane (dof = 1)"
    n = ctx.steps(60_000)
    n_arr = ctx.steps(4_000)
    seq = bench_inputs(n)
    arr_seq = [(np.array([pd]), np.array([p])) for pd, p in seq[:n_arr]]

    # The floor must be the same law as the product: compare τ over a short run.
    check = bench_inputs(2000)
    ctrl = make_controller("psmc2+aff", Gains(**PAPER_GAINS), DT, 1)
    ctrl.reset([check[0][0]], [check[0][1]])
    taus = [ctrl.step_scalar(pd, p) for pd, p in check]
    mismatch = max(
        abs(_floor_loop(check[: k + 1], T=DT, **PAPER_GAINS) - taus[k]) for k in range(0, 2000, 97)
    )
    n_sat = sum(abs(t) >= 20.0 for t in taus)

    scalar_loops: dict[str, Callable[[int], object]] = {
        "floor": lambda m: _floor_loop(seq[:m], T=DT, **PAPER_GAINS)
    }
    array_loops: dict[str, Callable[[int], object]] = {}
    for variant in VARIANTS:
        ctrl = make_controller(variant, Gains(**PAPER_GAINS), DT, 1)
        ctrl.reset([seq[0][0]], [seq[0][1]])

        def scalar_loop(m, step_scalar=ctrl.step_scalar):
            for pd, p in seq[:m]:
                step_scalar(pd, p)

        def array_loop(m, step=ctrl.step):
            for pd, p in arr_seq[:m]:
                step(pd, p)

        scalar_loops[variant] = scalar_loop
        array_loops[variant] = array_loop
    scalar = ctx.per_step_many(scalar_loops, n)
    array = ctx.per_step_many(array_loops, n_arr)
    floor = scalar["floor"]
    ctx.figures["floor_s"] = floor
    rows = [
        Row(sec, "floor: (36) inline, plain floats", floor * 1e6, "µs/step", 1.0,
            note=f"same τ as psmc2+aff to {mismatch:.1e} N; {n_sat / len(taus):.0%} saturated"),
    ]
    for variant in VARIANTS:
        s, a = scalar[variant], array[variant]
        ctx.figures[f"{variant}.step_scalar_s"] = s
        ctx.figures[f"{variant}.step_s"] = a
        rows.append(Row(sec, f"{variant}: step_scalar()", s * 1e6, "µs/step", s / floor))
        rows.append(Row(sec, f"{variant}: step() on (1,) arrays", a * 1e6, "µs/step", a / floor))
    return rows


# ---------------------------------------------------------------------------------------
# The 1-DOF closed loop on the fast paths
# ---------------------------------------------------------------------------------------


def _make_1dof(env_kind: str, sensor_kind: str):
    """Build (plant, f_d, m, b) for the pole or the rubber (Exp. I's virtual objects)."""
    if sensor_kind == "ideal":
        sensor = ForceSensor(SensorParams(), DT)
    else:
        sensor = ForceSensor(SensorParams(noise_std=0.05, cutoff_hz=100.0, seed=0), DT)
    if env_kind == "pole":
        env, m, b, p0 = Wall(), 5.0, 5.0, -1e-5  # light initial contact (Exp. I)
    else:
        env, m, b, p0 = RubberSheet(), 1.0, 1.0, -0.137 - 1e-3
    plant = Joint1DOF(Joint1DOFParams(), environment=env, sensor=sensor, dt=DT)
    plant.reset(p0)
    for name in ("position_scalar", "measured_force_scalar", "step_scalar"):
        if not callable(getattr(plant, name, None)):
            raise AttributeError(f"Joint1DOF has no {name}()")
    return plant, -5.0, m, b


def _make_lane(variant: str, env_kind: str, sensor_kind: str):
    """``(plant, f_d, servo, admittance)`` of :func:`_make_1dof`, with the paper's gains,
    the servo and the admittance reset at the plant's position."""
    plant, f_d, m, b = _make_1dof(env_kind, sensor_kind)
    servo = make_controller(variant, Gains(**PAPER_GAINS), DT, 1)
    adm = Admittance(m, b, DT, 1)
    p0 = plant.position_scalar()
    servo.reset([p0], [p0])
    adm.reset([p0])
    return plant, f_d, servo, adm


def _closed_loop(variant: str, env_kind: str, sensor_kind: str):
    """Return ``(loop, plant)``: ``loop(n)`` runs the closed loop n samples with five
    fast-path calls per sample (the per-call path; nothing recorded)."""
    plant, f_d, servo, adm = _make_lane(variant, env_kind, sensor_kind)
    pos, meas, adm_step = plant.position_scalar, plant.measured_force_scalar, adm.step_scalar
    servo_step, plant_step = servo.step_scalar, plant.step_scalar

    def loop(n: int) -> None:
        # The order of app.run.loop (docs/design.md): f(k), p(k) -> p_d(k) -> τ(k) -> plant.
        for _ in range(n):
            p = pos()
            f = meas()
            p_d = adm_step(f, f_d)
            tau = servo_step(p_d, p)
            plant_step(tau)

    return loop, plant


def _fused_loop(variant: str, env_kind: str, sensor_kind: str):
    """Return ``(loop, plant)``: ``loop(n)`` runs n samples of :func:`app.run.fast1dof.run_fused`
    into fresh lists p, p_d, τ, f, σ (what the experiments record), f_d given per sample."""
    plant, f_d, servo, adm = _make_lane(variant, env_kind, sensor_kind)
    reason = fused_reason(servo, adm, plant)
    if reason is not None:
        raise ValueError(f"fused kernel does not apply: {reason}")

    def loop(n: int) -> None:
        out = ([0.0] * n, [0.0] * n, [0.0] * n, [0.0] * n, [0.0] * n)
        run_fused(servo, adm, plant, [f_d] * n, None, out)

    return loop, plant


def _fused_mismatch(variant: str, env_kind: str, sensor_kind: str, n: int = 2000) -> float:
    """Largest |difference| of p, p_d, τ, f, σ between run_1dof's fused and per-call paths."""
    traces = []
    for fused in (True, False):
        plant, f_d, m, b = _make_1dof(env_kind, sensor_kind)
        lane = Lane(variant, make_controller(variant, Gains(**PAPER_GAINS), DT, 1),
                    Admittance(m, b, DT, 1), plant, f_d=lambda t, f_d=f_d: f_d)
        traces.append(run_1dof([lane], n * DT, DT, fused=fused)[0])
    a, b = traces
    return max(float(np.max(np.abs(getattr(a, s) - getattr(b, s))))
               for s in ("p", "p_d", "tau", "f", "sigma"))


@register
def closed_loop_section(ctx: BenchContext) -> list[Row]:
    """The 1-DOF closed loop: the fused kernel (app.run.fast1dof), the per-call fast paths, and
    the per-call breakdown."""
    sec = "1-DOF closed loop (fast paths)"
    try:
        _make_1dof("pole", "ideal")
    except (ImportError, AttributeError, TypeError, ValueError) as exc:
        return [na_row(sec, "closed loop", f"plants.joint1dof fast path unavailable: {exc}")]

    rows: list[Row] = []
    n = ctx.steps(50_000)
    cases = [
        ("psmc2+aff", "pole", "ideal"),
        ("psmc2+aff", "rubber", "ideal"),
        ("psmc2+aff", "pole", "noisy"),
        ("spid+aff", "pole", "ideal"),
    ]
    # The floor is timed again, in the same rounds as the loops, so that the ratio that
    # the target is about does not depend on when the machine was busy.
    seq = bench_inputs(n)
    loops: dict = {"floor": lambda m: _floor_loop(seq[:m], T=DT, **PAPER_GAINS)}
    plants = {}
    for case in cases:
        loops[("fused",) + case], plants[("fused",) + case] = _fused_loop(*case)
        loops[("calls",) + case], plants[("calls",) + case] = _closed_loop(*case)
    times = ctx.per_step_many(loops, n)
    floor_here = times.pop("floor")
    mismatch = _fused_mismatch(*cases[0], n=max(100, min(2000, n)))
    for key, s in times.items():
        path, variant, env, sensor = key
        plant = plants[key]
        ratio = s / floor_here
        how = ("fused kernel, records p p_d τ f σ" if path == "fused"
               else "5 calls/sample, no recording")
        name = f"{variant}, {env}, {sensor} sensor: {how}"
        note = f"wall {ctx.wall[key] * 1e6:.3f} µs" + ("" if plant.is_finite() else "; DIVERGED")
        if key == ("fused",) + cases[0]:
            ctx.figures["closed_loop_s"] = s
            ctx.figures["closed_loop_floor_ratio"] = ratio
            ok = ratio <= CLOSED_LOOP_MAX_FLOOR_RATIO
            note += (f"; floor re-timed alongside: {floor_here * 1e6:.3f} µs"
                     f"; same trace as the per-call path to {mismatch:.1e}")
            ctx.figures["closed_loop_wall_floor_ratio"] = ctx.wall[key] / ctx.wall["floor"]
            rows.append(Row(sec, name, s * 1e6, "µs/step", ratio,
                            f"<= {CLOSED_LOOP_MAX_FLOOR_RATIO:g}x floor", "PASS" if ok else "MISS",
                            note))
        else:
            if key == ("calls",) + cases[0]:
                ctx.figures["closed_loop_per_call_s"] = s
                ctx.figures["closed_loop_per_call_floor_ratio"] = ratio
            rows.append(Row(sec, name, s * 1e6, "µs/step", ratio, note=note))
    rows.extend(_breakdown(ctx, sec, floor_here))
    rows.extend(_runner_rows(ctx, sec, floor_here))
    return rows


def _breakdown(ctx: BenchContext, sec: str, floor: float | None) -> list[Row]:
    """Each fast-path call alone (same state as in the loop), to see where the time goes."""
    plant, f_d, m, b = _make_1dof("pole", "ideal")
    servo = make_controller("psmc2+aff", Gains(**PAPER_GAINS), DT, 1)
    adm = Admittance(m, b, DT, 1)
    n = ctx.steps(50_000)
    p0 = plant.position_scalar()
    parts = {
        "servo.step_scalar": lambda k, f=servo.step_scalar, x=p0: [
            f(x + 1e-4, x) for _ in range(k)
        ],
        "admittance.step_scalar": lambda k, f=adm.step_scalar: [f(-5.0, -5.0) for _ in range(k)],
        "plant.step_scalar (pole)": lambda k, f=plant.step_scalar: [f(0.0) for _ in range(k)],
        "plant.position_scalar + measured_force_scalar": lambda k, a=plant.position_scalar,
        b=plant.measured_force_scalar: [(a(), b()) for _ in range(k)],
        "(list-comprehension overhead)": lambda k: [None for _ in range(k)],
    }
    servo.reset([p0], [p0])
    adm.reset([p0])
    plant.reset(p0)
    times = ctx.per_step_many(parts, n)
    return [
        Row(sec, f"  part: {name}", s * 1e6, "µs/call", s / floor if floor else None)
        for name, s in times.items()
    ]


def _runner_rows(ctx: BenchContext, sec: str, floor: float) -> list[Row]:
    """The experiments' runner and app.run.loop.run, one lane, for reference (no target)."""
    rows = []
    duration = ctx.steps(2000) * DT

    def lane():
        plant, f_d, m, b = _make_1dof("pole", "ideal")
        return Lane("psmc2+aff", make_controller("psmc2+aff", Gains(**PAPER_GAINS), DT, 1),
                    Admittance(m, b, DT, 1), plant, f_d=lambda t: -5.0)

    def timed(fn) -> float:
        best = math.inf
        for _ in range(ctx.repeats):
            lanes = [lane()]
            t0 = time.thread_time()
            fn(lanes)
            best = min(best, time.thread_time() - t0)
        return best / round(duration / DT)

    try:
        s = timed(lambda lanes: run_1dof(lanes, duration, DT))
        rows.append(Row(sec, "app.experiments.common.run_1dof (fused; records traces)",
                        s * 1e6, "µs/step", s / floor))
        s = timed(lambda lanes: run_1dof(lanes, duration, DT, fused=False))
        rows.append(Row(sec, "run_1dof(fused=False) (per-call; records traces)", s * 1e6,
                        "µs/step", s / floor))
    except Exception as exc:  # noqa: BLE001 - report, never fail the bench
        rows.append(na_row(sec, "app.experiments.common.run_1dof", f"{type(exc).__name__}: {exc}"))
    try:
        s = timed(lambda lanes: run(lanes, duration, DT))
        rows.append(Row(sec, "app.run.loop.run (array path, records traces)", s * 1e6, "µs/step",
                        s / floor))
    except Exception as exc:  # noqa: BLE001
        rows.append(na_row(sec, "app.run.loop.run", f"{type(exc).__name__}: {exc}"))
    return rows


# ---------------------------------------------------------------------------------------
# The batched controller
# ---------------------------------------------------------------------------------------


def _batch_gains(n: int):
    rng = np.random.default_rng(0)
    g = {k: np.full((n, 1), v) for k, v in PAPER_GAINS.items()}
    g["K"] = g["K"] * rng.uniform(0.5, 1.5, (n, 1))  # a sweep: every row its own gains
    g["J"] = rng.uniform(0.0, 0.04, (n, 1))
    return Gains(**g)


@register
def batch_section(ctx: BenchContext) -> list[Row]:
    """Every variant with 10⁴ parameter sets of shape (10000, 1), one call per sample."""
    sec = f"batched servo, {BATCH_LANES} lanes (gains (N, 1))"
    lanes = BATCH_LANES
    gains = _batch_gains(lanes)
    rng = np.random.default_rng(1)
    inputs = [
        (rng.normal(0.0, 2e-3, (lanes, 1)), rng.normal(0.0, 2e-3, (lanes, 1))) for _ in range(8)
    ]
    n = ctx.steps(200)
    rows, loops = [], {}
    for variant in VARIANTS:
        ctrl = make_controller(variant, gains, DT, 1)
        if ctrl.step(*inputs[0]).shape != (lanes, 1):
            rows.append(na_row(sec, variant, "step() did not return (N, 1)"))
            continue

        def loop(m, step=ctrl.step):
            for k in range(m):
                step(*inputs[k & 7])

        loops[variant] = loop
    for variant, s in ctx.per_step_many(loops, n).items():
        rate = lanes / s
        ctx.figures[f"{variant}.batch_lane_steps_per_s"] = rate
        ok = rate >= BATCH_MIN_LANE_STEPS
        rows.append(Row(sec, variant, rate, "lane-steps/s", None,
                        f">= {BATCH_MIN_LANE_STEPS:.0e}", "PASS" if ok else "MISS",
                        f"{s * 1e6:.0f} µs per call"))
    return rows
