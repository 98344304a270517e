"""The admittance virtual object (6), discretised by backward Euler (corrected (40)).

.. math::

    m\\ddot p_d = -b\\dot p_d - f + f_d                              \\quad (6)
    v_d(k) = (m v_d(k-1) - T(f(k) - f_d(k))) / (m + bT)            \\quad (40a)
    p_d(k) = p_d(k-1) + T v_d(k)                                   \\quad (40b)

(docs/errata.md: the printed (40a) swaps m and b.) ``f`` is the force from the robot to the
environment and the hand, so pushing the environment (f < 0) drives p_d positive.

**Limits on the virtual object (a departure from the paper).** The paper's (40) has no
limits: its virtual object goes wherever the force sends it. On a robot with joint limits
that is a trap: the virtual object runs past a limit the robot cannot follow, nothing
brings it back once the force is gone (f = 0 leaves it where it is), and the servo pushes
into the limit at |τ| = F for ever. Cropping the servo's input instead is not enough,
because the virtual object keeps integrating beyond the crop (ros2_controllers #1867).
So the limits act on the virtual object's own state, after (40a) and (40b):

.. math::

    v_d(k) \\leftarrow \\mathrm{clip}(v_d(k), -\\bar v, \\bar v)      \\quad \\text{(before (40b))}
    p_d(k) \\ge p_{max}: \\, p_d(k) = p_{max}, \\, v_d(k) = \\min(v_d(k), 0)
    p_d(k) \\le p_{min}: \\, p_d(k) = p_{min}, \\, v_d(k) = \\max(v_d(k), 0)

i.e. the object stops at a limit as at an inelastic end stop: the outward velocity is
zeroed and nothing is stored, so a force pointing back moves it off the limit at once
(no windup). Strictly inside the limits (and below ``v_max``) every operation is the
paper's (40), bit for bit; without limits (the default, and the 1-DOF robot) the code path
is the paper's. The arm's lanes pass the URDF limits (``app.run.arm_lanes.ArmLane``).
"""

from __future__ import annotations

import numpy as np

from .gains import GainError, check_dt, check_value
from .scalar_step import ScalarStep


class Admittance(ScalarStep):
    """Virtual object of mass ``m`` [kg] and damping ``b`` [N·s/m], per DOF or per lane.

    Optional limits on its own state (module docstring): ``lower`` / ``upper`` position
    limits [m or rad] and a speed limit ``v_max`` [m/s or rad/s], scalars or per DOF
    (``±inf`` / ``inf`` for none); see :meth:`set_limits`.
    """

    def __init__(self, m=1.0, b=1.0, dt: float = 1e-3, dof: int = 1, *, lower=None,
                 upper=None, v_max=None) -> None:
        if int(dof) != dof or dof < 1:
            raise GainError(f"dof must be a positive integer, got {dof!r}")
        self.dt = check_dt(dt)
        self.dof = int(dof)
        self._shape: tuple[int, ...] | None = None
        self.set_params(m, b)
        self.set_limits(lower, upper, v_max)

    def set_limits(self, lower=None, upper=None, v_max=None) -> None:
        """Position limits ``lower <= p_d <= upper`` and speed limit ``|v_d| <= v_max``.

        Each is a scalar or a ``(dof,)`` array; None (or ``∓inf`` / ``inf`` everywhere)
        means no such limit. Applied from the next step; the state is not moved now.

        Raises:
            GainError: a NaN, a wrong shape, ``lower > upper`` or ``v_max <= 0``.
        """
        lo = self._limit_row("lower", lower, -np.inf)
        hi = self._limit_row("upper", upper, np.inf)
        vm = self._limit_row("v_max", v_max, np.inf)
        if np.any(lo > hi):
            bad = np.flatnonzero(lo > hi)
            raise GainError(f"lower limit above upper limit at index {', '.join(map(str, bad))}: "
                            f"lower = {lo[bad].tolist()}, upper = {hi[bad].tolist()}")
        if np.any(vm <= 0.0):
            raise GainError(f"v_max = {v_max!r} is out of range; allowed range (0, inf]")
        self.has_position_limits = bool(np.isfinite(lo).any() or np.isfinite(hi).any())
        self.has_speed_limit = bool(np.isfinite(vm).any())
        #: ``(lower, upper, v_max)`` as read-only ``(dof,)`` arrays (a new tuple on each set).
        self.limits = (lo, hi, vm)
        self._limits_scalar = (float(lo[0]), float(hi[0]), float(vm[0]))

    def _limit_row(self, name: str, value, default: float) -> np.ndarray:
        if value is None:
            row = np.full(self.dof, default)
        else:
            try:
                row = np.array(np.broadcast_to(np.asarray(value, dtype=float), (self.dof,)))
            except (TypeError, ValueError):
                raise GainError(
                    f"{name} must be a number or {self.dof} numbers, got {value!r}"
                ) from None
            if np.isnan(row).any():
                raise GainError(f"{name} must not be NaN, got {value!r}")
        row.setflags(write=False)
        return row

    def set_params(self, m, b) -> None:
        """Change m and b live (validated: m > 0, b >= 0); the velocity state is kept."""
        m = check_value("m", m, strict=True)
        b = check_value("b", b)
        if self._shape is not None:
            for name, v in (("m", m), ("b", b)):
                try:
                    fits = np.broadcast_shapes(np.shape(v), self._shape) == self._shape
                except ValueError:
                    fits = False
                if not fits:
                    raise GainError(
                        f"{name} with shape {np.shape(v)} does not fit state {self._shape}"
                    )
        self.m, self.b = m, b
        T = self.dt
        den = m + b * T
        self._ca = m / den
        self._cb = T / den
        self._scalar = (float(np.ravel(self._ca)[0]), float(np.ravel(self._cb)[0]))

    @property
    def coefficient_arrays(self) -> tuple:
        """(c_a, c_b) of the backward-Euler step, one value (or array of lanes) each:
        ``v_d(k) = c_a v_d(k-1) - c_b (f - f_d)``."""
        return self._ca, self._cb

    def reset(self, p_d0, v_d0=0.0) -> None:
        """Start at ``p_d0`` with velocity ``v_d0`` (at rest by default)."""
        p = np.array(p_d0, dtype=float, ndmin=1)
        if p.ndim > 2 or p.shape[-1] != self.dof:
            raise ValueError(
                f"state must have shape ({self.dof},) or (batch, {self.dof}), got {p.shape}"
            )
        self._shape = p.shape
        self.set_params(self.m, self.b)
        self.p_d = p.copy()
        self.v_d = np.broadcast_to(np.asarray(v_d0, dtype=float), p.shape).copy()
        self._s = [float(self.p_d.flat[0]), float(self.v_d.flat[0])]

    def step(self, f, f_d=0.0) -> np.ndarray:
        """(40a)-(40b): advance one sample with measured ``f(k)`` and desired ``f_d(k)``;
        then the limits of the module docstring, if any are set."""
        v_d = self._ca * self.v_d - self._cb * (np.asarray(f, dtype=float) - f_d)
        lo, hi, vm = self.limits
        if self.has_speed_limit:
            v_d = np.minimum(np.maximum(v_d, -vm), vm)
        p_d = self.p_d + self.dt * v_d
        if self.has_position_limits:
            over, under = p_d >= hi, p_d <= lo  # at a limit: no outward velocity
            if over.any() or under.any():
                p_d = np.where(over, hi, np.where(under, lo, p_d))
                v_d = np.where((over & (v_d > 0.0)) | (under & (v_d < 0.0)), 0.0, v_d)
        self.v_d, self.p_d = v_d, p_d
        return self.p_d

    def step_scalar(self, f: float, f_d: float = 0.0) -> float:
        """(40) in plain Python floats for one scalar lane (with the limits, if set)."""
        ca, cb = self._scalar
        p_d, v_d = self._s
        v_d = ca * v_d - cb * (f - f_d)
        if self.has_speed_limit or self.has_position_limits:
            lo, hi, vm = self._limits_scalar
            v_d = vm if v_d > vm else (-vm if v_d < -vm else v_d)
            p_d += self.dt * v_d
            if p_d >= hi:
                p_d, v_d = hi, min(v_d, 0.0)
            elif p_d <= lo:
                p_d, v_d = lo, max(v_d, 0.0)
        else:
            p_d += self.dt * v_d
        self._s = [p_d, v_d]
        return p_d

    @property
    def state_scalar(self) -> tuple[float, float]:
        """``(p_d, v_d)`` of the scalar lane."""
        return self._s[0], self._s[1]
