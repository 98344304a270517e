"""The closed loop that every headless experiment, the bench and the web app share.

Data flows one way (docs/design.md): hand and environment -> plant -> sensor -> admittance
-> servo -> plant. At sample k:

1. the plant reports ``p(k)`` and the sensor reading ``f(k)`` (robot -> environment and
   hand, mapped to the servo's coordinates: the arc for 1-DOF, ``Jᵀf`` per joint for an arm);
2. the virtual object gives ``p_d(k) = adm.step(f(k), f_d(t_k))``;
3. the servo gives ``τ(k) = servo.step(p_d(k), p(k))``;
4. the plant integrates ``τ(k)`` over ``[k, k+1)``.
"""

from __future__ import annotations

import dataclasses
from typing import Callable, Protocol, Sequence, Union

import numpy as np

from controllers import Admittance, Servo
from controllers.errors import PsmcError

ForceSchedule = Callable[[float], Union[float, np.ndarray]]


class Plant(Protocol):
    """What the loop needs from a plant (see ``plants/``)."""

    dof: int

    def position(self) -> np.ndarray:
        """``p(k)``, shape ``(dof,)``."""

    def measured_force(self) -> np.ndarray:
        """Sensor reading ``f(k)`` in the servo's coordinates, shape ``(dof,)``."""

    def step(self, tau: np.ndarray) -> None:
        """Apply ``τ(k)`` over one sample."""

    def is_finite(self) -> bool:
        """False once the state has diverged (non-finite or runaway)."""


class DivergedError(PsmcError, RuntimeError):
    """A lane's state became non-finite or ran away."""


@dataclasses.dataclass
class Lane:
    """One servo scheme closing the loop around its own plant."""

    name: str
    servo: Servo
    admittance: Admittance
    plant: Plant
    f_d: ForceSchedule = lambda t: 0.0
    diverged: bool = False

    def reset(self) -> None:
        """Start the servo and the virtual object at rest on the plant's position."""
        p0 = self.plant.position()
        self.admittance.reset(p0)
        self.servo.reset(p0, p0)
        self.diverged = False
        self.last = StepSample.zeros(self.plant.dof)

    def step(self, t: float) -> "StepSample":
        """Steps 1-4 of the module docstring at time ``t``; returns what was seen."""
        p = self.plant.position()
        f = self.plant.measured_force()
        f_d = self.f_d(t)
        p_d = self.admittance.step(f, f_d)
        tau = self.servo.step(p_d, p)
        self.plant.step(tau)
        F = self.servo.effective_gains.F
        sample = StepSample(p=p, p_d=p_d.copy(), tau=tau, f=f, f_d=np.broadcast_to(f_d, p.shape),
                            sigma=np.asarray(self.servo.sigma).copy(),
                            saturated=np.abs(tau) >= F * (1 - 1e-12))
        self.last = sample
        if not self.plant.is_finite():
            self.diverged = True
        return sample


@dataclasses.dataclass
class StepSample:
    """Signals of one lane at one sample (each shape ``(dof,)``)."""

    p: np.ndarray
    p_d: np.ndarray
    tau: np.ndarray
    f: np.ndarray
    f_d: np.ndarray
    sigma: np.ndarray
    saturated: np.ndarray

    @staticmethod
    def zeros(dof: int) -> "StepSample":
        """An all-zero sample (before the first step)."""
        z = np.zeros(dof)
        return StepSample(z, z, z, z, z, z, np.zeros(dof, bool))


SIGNALS = ("p", "p_d", "tau", "f", "f_d", "sigma", "saturated")


@dataclasses.dataclass
class Trace:
    """Recorded signals of one lane: arrays of shape ``(n, dof)``, plus time ``t`` ``(n,)``."""

    name: str
    t: np.ndarray
    p: np.ndarray
    p_d: np.ndarray
    tau: np.ndarray
    f: np.ndarray
    f_d: np.ndarray
    sigma: np.ndarray
    saturated: np.ndarray
    extra: dict = dataclasses.field(default_factory=dict)


def start(lanes: Sequence[Lane], duration: float, dt: float, reset: bool) -> int:
    """The start of a run of ``lanes``: reset every lane if ``reset``; returns the sample
    count ``round(duration / dt)`` (:func:`run`, :func:`app.run.arm_lanes.run_arm`)."""
    if reset:
        for lane in lanes:
            lane.reset()
    return int(round(duration / dt))


def run(
    lanes: Sequence[Lane],
    duration: float,
    dt: float,
    before_step: Callable[[float, int], None] | None = None,
    progress: bool | str = False,
    reset: bool = True,
) -> list[Trace]:
    """Step all lanes together for ``duration`` seconds and record their signals.

    Args:
        lanes: the lanes (each with its own plant state).
        duration: simulated time in [s].
        dt: sample time in [s]; must equal the servos' and admittances' dt.
        before_step: called as ``before_step(t, k)`` before each sample (scripted hands).
        progress: show a tqdm bar (a string is used as its description).
        reset: reset every lane first.

    Raises:
        DivergedError: when a lane's plant state stops being finite.
    """
    n = start(lanes, duration, dt, reset)
    bufs = []
    for lane in lanes:
        d = lane.plant.dof
        bufs.append({s: np.zeros((n, d), bool if s == "saturated" else float) for s in SIGNALS})
    steps = range(n)
    if progress:
        from tqdm import tqdm

        steps = tqdm(steps, desc=progress if isinstance(progress, str) else "simulating",
                     unit="step", unit_scale=True, leave=False, mininterval=0.25)
    for k in steps:
        t = k * dt
        if before_step is not None:
            before_step(t, k)
        for lane, buf in zip(lanes, bufs):
            s = lane.step(t)
            if lane.diverged:
                raise DivergedError(f"lane {lane.name!r} diverged at t = {t:.3f} s")
            for name in SIGNALS:
                buf[name][k] = getattr(s, name)
    t = np.arange(n) * dt
    return [Trace(name=lane.name, t=t, **buf) for lane, buf in zip(lanes, bufs)]
