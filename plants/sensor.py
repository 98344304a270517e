"""Force sensor: the true force plus seeded Gaussian noise, through an optional low-pass
and an optional pure delay of whole samples.

The reading follows the paper's sign (docs/errata.md): ``f`` is the force from the robot to the
environment and the hand. The sensor is sampled once per control period ``dt`` and the
reading at sample k is what the admittance uses at k (docs/design.md).

Works for plain floats (the 1-DOF fast path, :meth:`ForceSensor.measure_scalar`) and
for numpy arrays of any fixed shape, e.g. the arm's 3-D force (:meth:`ForceSensor.measure`).

Filters (both with DC gain exactly 1):

- ``order = 1``: exact discretisation of ``y' = ω_c (x - y)``:
  ``y(k) = y(k-1) + α (x(k) - y(k-1))``, ``α = 1 - exp(-ω_c dt)``.
- ``order = 2``: Butterworth biquad (Q = 1/√2) by the bilinear transform with the cutoff
  pre-warped, in direct form II transposed.

Delay: with ``delay = d`` samples the reading at sample k is the (noisy, filtered) value
the sensor formed at sample ``k - d``; before the first ``d`` samples it is the value of the
steady state :meth:`ForceSensor.reset` started from (the force at the reset, no noise).
``d = 0`` is no delay. The same buffer serves floats and arrays.
"""

from __future__ import annotations

import collections
import dataclasses
import math
import random

import numpy as np

from controllers.errors import PsmcError


class SensorError(PsmcError, ValueError):
    """A sensor parameter is out of its allowed range."""


@dataclasses.dataclass(frozen=True)
class SensorParams:
    """Force-sensor model.

    Attributes:
        noise_std: standard deviation of additive white Gaussian noise in [N], >= 0.
            The default 0 gives an ideal sensor (the experiments' default, so that their
            metrics are deterministic functions of the dynamics).
        cutoff_hz: low-pass cutoff in [Hz] (None: no filter); must be below Nyquist.
        order: 1 or 2 (see module docstring).
        seed: seed of the noise generator; the same seed repeats the same noise.
        delay: pure delay of the reading in whole samples, 0..MAX_DELAY (0: none).
    """

    noise_std: float = 0.0
    cutoff_hz: float | None = None
    order: int = 1
    seed: int = 0
    delay: int = 0

    def __post_init__(self) -> None:
        try:
            noise = float(self.noise_std)
        except (TypeError, ValueError):
            raise SensorError(f"noise_std must be a number, got {self.noise_std!r}") from None
        if not math.isfinite(noise) or noise < 0.0:
            raise SensorError(f"noise_std = {self.noise_std!r} is out of range; allowed [0, inf)")
        object.__setattr__(self, "noise_std", noise)
        if self.cutoff_hz is not None:
            try:
                fc = float(self.cutoff_hz)
            except (TypeError, ValueError):
                raise SensorError(
                    f"cutoff_hz must be a number or None, got {self.cutoff_hz!r}"
                ) from None
            if not math.isfinite(fc) or fc <= 0.0:
                raise SensorError(
                    f"cutoff_hz = {self.cutoff_hz!r} is out of range; allowed (0, inf) or None"
                )
            object.__setattr__(self, "cutoff_hz", fc)
        if self.order not in (1, 2):
            raise SensorError(f"order = {self.order!r} is out of range; allowed 1 or 2")
        if (
            isinstance(self.seed, bool)
            or not isinstance(self.seed, (int, np.integer))
            or self.seed < 0
        ):
            raise SensorError(f"seed = {self.seed!r} is out of range; allowed integers >= 0")
        d = self.delay
        if isinstance(d, float) and d.is_integer():
            d = int(d)
        if (isinstance(d, bool) or not isinstance(d, (int, np.integer))
                or not 0 <= d <= MAX_DELAY):
            raise SensorError(f"delay = {self.delay!r} is out of range; allowed whole samples "
                              f"0..{MAX_DELAY}")
        object.__setattr__(self, "delay", int(d))


#: Longest sensor delay in samples (1 s at the paper's 1 ms).
MAX_DELAY = 1000


class ForceSensor:
    """Samples the true force once per ``dt``; adds noise, then low-passes.

    ``reset(f0)`` starts the filter in steady state at ``f0``; ``measure(f)`` returns the
    reading for sample k and keeps it in :attr:`reading`.
    """

    def __init__(self, params: SensorParams | None = None, dt: float = 1e-3) -> None:
        self.params = params if params is not None else SensorParams()
        if not isinstance(self.params, SensorParams):
            raise SensorError(f"params must be a SensorParams, got {type(self.params).__name__}")
        try:
            self.dt = float(dt)
        except (TypeError, ValueError):
            raise SensorError(f"dt must be a number, got {dt!r}") from None
        if not math.isfinite(self.dt) or self.dt <= 0.0:
            raise SensorError(f"dt = {dt!r} is out of range; allowed (0, inf)")
        fc = self.params.cutoff_hz
        if fc is not None and fc >= 0.5 / self.dt:
            raise SensorError(
                f"cutoff_hz = {fc:g} is out of range; allowed (0, {0.5 / self.dt:g}) (Nyquist)"
            )
        self._coeffs = self._design()
        self.reset(0.0)

    @property
    def is_ideal(self) -> bool:
        """True when the reading equals the true force (no noise, no filter, no delay)."""
        p = self.params
        return p.noise_std == 0.0 and p.cutoff_hz is None and p.delay == 0

    # -- the scalar filter's state, for app.run.batch1dof, which runs the filter compiled --
    @property
    def filter_coefficients(self):
        """The low-pass filter's coefficients: None (no filter), ``(b0,)`` (first order) or
        ``(b0, b1, b2, a1, a2)`` (second order)."""
        return self._coeffs

    @property
    def filter_state(self):
        """``(y, z1, z2)``: the filter's output and its two delay states (settable: a compiled
        runner of the filter, :mod:`app.run.fast1dof`, writes back where it stopped)."""
        return self._y, self._z1, self._z2

    @filter_state.setter
    def filter_state(self, value) -> None:
        self._y, self._z1, self._z2 = value

    @property
    def delay_line(self):
        """The readings waiting out the delay, oldest first (a deque)."""
        return self._delay

    @property
    def rng(self):
        """The noise generator (``random.Random``, seeded by ``params.seed``)."""
        return self._rng

    def _design(self):
        fc, order = self.params.cutoff_hz, self.params.order
        if fc is None:
            return None
        if order == 1:
            return (1.0 - math.exp(-2.0 * math.pi * fc * self.dt),)
        # Bilinear-transform Butterworth with pre-warping (Q = 1/sqrt 2).
        k = math.tan(math.pi * fc * self.dt)
        q = 1.0 / math.sqrt(2.0)
        norm = 1.0 / (1.0 + k / q + k * k)
        b0 = k * k * norm
        b1 = 2.0 * b0
        b2 = b0
        a1 = 2.0 * (k * k - 1.0) * norm
        a2 = (1.0 - k / q + k * k) * norm
        return (b0, b1, b2, a1, a2)

    def dc_gain(self) -> float:
        """The filter's gain at 0 Hz (1 up to rounding)."""
        c = self._coeffs
        if c is None or len(c) == 1:
            return 1.0
        b0, b1, b2, a1, a2 = c
        return (b0 + b1 + b2) / (1.0 + a1 + a2)

    def reset(self, f0=0.0):
        """Restart the noise stream and put the filter in steady state at ``f0``.

        Returns the reading at sample 0 (``f0`` plus noise, filtered).
        """
        self._rng = random.Random(self.params.seed)
        self._nprng = np.random.default_rng(self.params.seed)
        f0_arr = np.asarray(f0, dtype=float)
        self._scalar = f0_arr.ndim == 0
        if self._scalar:
            x = float(f0_arr)
            self._y = x
            self._z1 = 0.0
            self._z2 = 0.0
        else:
            x = f0_arr.copy()
            self._y = x.copy()
            self._z1 = np.zeros_like(x)
            self._z2 = np.zeros_like(x)
        self._init_biquad_state(x)
        d = self.params.delay
        self._delay = (collections.deque([x if self._scalar else x.copy() for _ in range(d)])
                       if d else None)
        self.reading = x if self._scalar else x.copy()
        return self.measure(f0)

    def _init_biquad_state(self, x) -> None:
        c = self._coeffs
        if c is None or len(c) != 5:
            return
        b0, b1, b2, a1, a2 = c
        # Steady state of direct form II transposed with constant input x and output x.
        self._z2 = (b2 - a2) * x
        self._z1 = (b1 - a1) * x + self._z2

    def measure_scalar(self, f: float) -> float:
        """Reading [N] at this sample for the true force ``f`` [N] (plain floats)."""
        sd = self.params.noise_std
        x = f + sd * self._rng.gauss(0.0, 1.0) if sd > 0.0 else f
        y = self._filter(x)
        if self._delay is not None:
            self._delay.append(y)
            y = self._delay.popleft()
        self.reading = y
        return y

    def _filter(self, x):
        """One sample of the low-pass (none, 1st or 2nd order) on a float or an array."""
        c = self._coeffs
        if c is None:
            y = x
        elif len(c) == 1:
            y = self._y + c[0] * (x - self._y)
        else:
            b0, b1, b2, a1, a2 = c
            y = b0 * x + self._z1
            self._z1 = b1 * x - a1 * y + self._z2
            self._z2 = b2 * x - a2 * y
        self._y = y
        return y

    def measure(self, f):
        """Reading for the true force ``f``: a float for a float, an array for an array.

        Floats use the same generator and arithmetic as :meth:`measure_scalar`; arrays
        draw their noise from a numpy generator seeded with the same seed.
        """
        if self._scalar:
            return self.measure_scalar(float(f))
        x = np.array(f, dtype=float)
        sd = self.params.noise_std
        if sd > 0.0:
            x = x + sd * self._nprng.standard_normal(x.shape)
        y = self._filter(x)
        if self._delay is not None:
            self._delay.append(y.copy())
            y = self._delay.popleft()
        self.reading = y.copy()
        return self.reading


__all__ = ["MAX_DELAY", "ForceSensor", "SensorError", "SensorParams"]
