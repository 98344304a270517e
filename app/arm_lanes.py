"""Lanes for the arm: joint-space admittance (Sec. V-E), one servo and virtual object per joint.

Each joint j has its own virtual object ``m_j p̈_d,j = −b_j ṗ_d,j − (J(q)ᵀ f)_j + f_d,j``
(corrected (40)) and its own servo (36) or (7) with per-joint gains. Servo, admittance and
plant all work on ``(dof,)`` arrays, so a step has no Python loop over joints.

:func:`run_arm` is :func:`app.loop.run` for arm lanes with preallocated buffers, a
scripted hand and the task-space signals (tool point, 3-D force, hand target) recorded in
``Trace.extra``; it calls the same methods in the same order, so it gives the same traces.
"""

from __future__ import annotations

import time
from typing import Callable, Sequence

import numpy as np

from app.loop import DivergedError, Lane, Trace
from controllers import LABELS, Admittance, Gains, make_controller
from plants.arm import Arm, ArmParams
from plants.hand import HandParams, SpringHand
from plants.sensor import ForceSensor, SensorParams

DT = 1e-3


def make_arm_lane(variant: str, gains: Gains, virtual_object: tuple, *,
                  arm_params: ArmParams | None = None, environment=None,
                  hand: HandParams | None = None, sensor: SensorParams | None = None,
                  f_d: Callable[[float], object] | None = None, name: str | None = None,
                  dt: float = DT) -> Lane:
    """One arm lane: a fresh :class:`~plants.arm.Arm` at rest, servo ``variant``, virtual object.

    Args:
        variant: one of ``controllers.VARIANTS``.
        gains: per-joint :class:`~controllers.Gains` (arrays of length ``dof`` or scalars).
        virtual_object: ``(m, b)`` [kg·m², N·m·s/rad], scalars or per-joint arrays.
        arm_params: the arm (default :class:`ArmParams()`: UR5, joint space, compensated).
        environment: task-space contact (``plants.task_env``) or None.
        hand: the spring-damper hand's parameters (default ``HandParams()``).
        sensor: force-sensor parameters (default ideal).
        f_d: desired joint torque schedule ``f_d(t)`` (default 0, as in Exp. IV).
        name: lane name (default the paper's label of ``variant``).
    """
    arm = Arm(arm_params or ArmParams(), dt=dt, environment=environment,
              hand=SpringHand(hand or HandParams()),
              sensor=ForceSensor(sensor, dt) if sensor is not None else None)
    dof = arm.dof
    m, b = virtual_object
    zero = np.zeros(dof)
    return Lane(name=name or LABELS.get(variant, variant),
                servo=make_controller(variant, gains, dt, dof),
                admittance=Admittance(m, b, dt, dof), plant=arm,
                f_d=f_d if f_d is not None else (lambda t: zero))


def make_arm_lanes(variants: Sequence[str], gains: Gains, virtual_object: tuple,
                   **kwargs) -> list[Lane]:
    """:func:`make_arm_lane` for each variant (each lane its own arm)."""
    return [make_arm_lane(v, gains, virtual_object, **kwargs) for v in variants]


EXTRA = ("x", "xdot", "f_sensor", "x_h")


def run_arm(lanes: Sequence[Lane], duration: float, dt: float = DT, hand_motion=None,
            progress: bool | str = False, reset: bool = True, check_every: int = 50) -> list[Trace]:
    """Step arm lanes together; record joint signals and task-space extras.

    Order at sample k (DESIGN.md): hand target x_h(t_k) set, then for each lane p(k), f(k)
    read, ``p_d(k) = adm.step(f, f_d)``, ``τ(k) = servo.step(p_d, p)``, ``plant.step(τ)``.

    ``Trace.extra`` holds ``x`` (tool point [m]), ``xdot`` [m/s], ``f_sensor`` (3-D force
    robot -> hand and environment [N]) and ``x_h`` (hand target, NaN when no hand), each
    ``(n, 3)``.

    Raises:
        DivergedError: a lane's arm state became non-finite or ran away.
    """
    n = int(round(duration / dt))
    if reset:
        for lane in lanes:
            lane.reset()
    bufs = []
    for lane in lanes:
        d = lane.plant.dof
        buf = {s: np.zeros((n, d)) for s in ("p", "p_d", "tau", "f", "f_d", "sigma")}
        buf.update({s: np.full((n, 3), np.nan) for s in EXTRA})
        bufs.append(buf)
    steps = range(n)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=n, desc=progress if isinstance(progress, str) else "simulating arm",
                   unit="step", unit_scale=True, leave=False, mininterval=0.25)
    for k in steps:
        t = k * dt
        target = hand_motion.target(t) if hand_motion is not None else None
        for lane, buf in zip(lanes, bufs):
            arm = lane.plant
            if hand_motion is not None:
                arm.hand_target = target
            p = arm.position()
            f = arm.measured_force()
            f_d = lane.f_d(t)
            buf["x"][k] = arm.x
            buf["xdot"][k] = arm.xdot
            buf["f_sensor"][k] = arm.f_sensor
            if target is not None:
                buf["x_h"][k] = target
            p_d = lane.admittance.step(f, f_d)
            tau = lane.servo.step(p_d, p)
            arm.step(tau)
            buf["p"][k], buf["p_d"][k], buf["tau"][k] = p, p_d, tau
            buf["f"][k], buf["f_d"][k], buf["sigma"][k] = f, f_d, lane.servo.sigma
        if k % check_every == check_every - 1 or k == n - 1:
            if bar is not None:
                bar.update(min(check_every, n - bar.n))
            for lane in lanes:
                if not lane.plant.is_finite():
                    lane.diverged = True
                    raise DivergedError(f"lane {lane.name!r} diverged by t = {t:.3f} s")
    if bar is not None:
        bar.close()
    t = np.arange(n) * dt
    out = []
    for lane, buf in zip(lanes, bufs):
        F = np.broadcast_to(np.asarray(lane.servo.effective_gains.F, float), (lane.plant.dof,))
        extra = {s: buf.pop(s) for s in EXTRA}
        saturated = np.abs(buf["tau"]) >= F * (1 - 1e-12)
        out.append(Trace(name=lane.name, t=t, **buf, saturated=saturated, extra=extra))
    return out


# -- bench ---------------------------------------------------------------------------------
def _time_per_call(fn: Callable[[], object], n: int) -> float:
    """Best of three runs of ``n`` calls, seconds per call."""
    best = float("inf")
    for _ in range(3):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        best = min(best, (time.perf_counter() - t0) / n)
    return best


def bench_rows(n: int = 3000) -> list[tuple[str, float, str]]:
    """Arm figures for ``psmc-tuner bench``: ``(name, value, unit)`` rows.

    * bare ``pinocchio.aba`` on the UR5 [µs];
    * one full closed-loop arm step (servo + admittance + dynamics + friction + hand +
      sensor) with PSMC2+AFF while the hand drags the tool, and its ratio to aba;
    * the real-time factor of three lanes (PSMC2+AFF, PSMC+AFF, SPID+AFF) stepped together.
    """
    import pinocchio as pin

    from app.experiments.exp4 import exp4_setup

    setup = exp4_setup()
    arm = Arm(setup.arm_params)
    q, v, tau = arm.q.copy(), np.full(arm.nv, 0.1), np.zeros(arm.nv)
    aba = _time_per_call(lambda: pin.aba(arm.model, arm.data, q, v, tau), 20 * n)

    lanes = setup.lanes(("psmc2+aff",))
    hand = setup.circle
    for lane in lanes:
        lane.reset()
    k = [0]

    def one_step():
        t = k[0] * DT
        k[0] += 1
        lane = lanes[0]
        lane.plant.hand_target = hand.target(t)
        lane.step(t)

    for _ in range(2500):  # into the circle, where torques saturate
        one_step()
    step = _time_per_call(one_step, n)

    lanes3 = setup.lanes(("psmc2+aff", "psmc+aff", "spid+aff"))
    t0 = time.perf_counter()
    run_arm(lanes3, 2.0, DT, hand_motion=hand)
    rtf = 2.0 / (time.perf_counter() - t0)
    return [
        ("arm: bare pinocchio.aba (UR5)", aba * 1e6, "µs"),
        ("arm: closed-loop step, 1 lane (PSMC2+AFF)", step * 1e6, "µs"),
        ("arm: closed-loop step / aba", step / aba, "x (target <= 8)"),
        ("arm: 3 lanes real-time factor (run_arm)", rtf, "x real time (target >= 10)"),
    ]
