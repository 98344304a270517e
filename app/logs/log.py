"""A robot log in memory: the signals, their checks, and the resampling rule.

Every reader (:mod:`app.logs.csvlog`, :mod:`app.logs.mcaplog`, :mod:`app.logs.rrdlog`)
returns a :class:`Log` in SI units on its own time base; :func:`check_log` refuses what
cannot be replayed with one line that says what and where, and :func:`resample` puts the
log on the preset's sample grid.

**Resampling rule** (stated once, used everywhere): the grid is ``t_k = t_0 + k dt`` for
``k = 0 .. floor((t_end - t_0) / dt)``. Positions, velocities, forces and ``f_d`` are
interpolated linearly between the two neighbouring log samples; the torque ``τ`` is held
(zero-order hold: the last log sample at or before ``t_k``), since ``τ(k)`` acts over
``[k, k+1)``. A log already sampled at ``dt`` (every interval within 1e-6 dt of it) is
taken sample by sample, unchanged. A log without velocities gets them by central
differences of the resampled positions (one-sided at the ends).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from controllers.errors import PsmcError


class LogError(PsmcError, ValueError):
    """A log cannot be read or replayed; the message is one line: what and where."""


#: A gap: an interval longer than this many times the median interval.
GAP_FACTOR = 5.0


@dataclasses.dataclass
class Log:
    """Signals of one log, SI units, shape ``(N,)`` for time and ``(N, n)`` per joint.

    Attributes:
        t: sample times [s], strictly increasing.
        q: positions [m] (1-DOF robot, prismatic joints) or [rad] (revolute joints).
        v: velocities or None (then differentiated by :func:`resample`).
        tau: actuator forces / torques [N] / [N·m] or None.
        f: force from the robot to the environment and the hand: per joint ``(N, n)``
            (``f1..fn``), or a Cartesian force ``(N, 3)`` when ``f_kind == "wrench"``; or None.
        f_d: the desired force ``(N,)`` or None.
        source: file name (for messages).
        joint_names: names of the joints.
        position_unit: ``"m"`` or ``"rad"``: what the log's positions are (None: not
            stated, taken to be the plant's).
        f_kind: ``"joint"`` or ``"wrench"``.
    """

    t: np.ndarray
    q: np.ndarray
    v: np.ndarray | None = None
    tau: np.ndarray | None = None
    f: np.ndarray | None = None
    f_d: np.ndarray | None = None
    source: str = "<log>"
    joint_names: list[str] = dataclasses.field(default_factory=list)
    position_unit: str | None = None
    f_kind: str = "joint"

    @property
    def n_joints(self) -> int:
        return int(self.q.shape[1])

    @property
    def duration(self) -> float:
        return float(self.t[-1] - self.t[0]) if len(self.t) else 0.0

    def signals(self) -> dict[str, np.ndarray]:
        """The present signals by name (``q``, ``v``, ``tau``, ``f``, ``f_d``)."""
        out = {"q": self.q}
        for name in ("v", "tau", "f", "f_d"):
            value = getattr(self, name)
            if value is not None:
                out[name] = value
        return out

    def summary(self) -> str:
        """A few lines for ``psmc-tuner log show``."""
        dts = np.diff(self.t)
        lines = [
            f"{self.source}: {len(self.t)} samples, {self.duration:.3f} s, "
            f"{self.n_joints} joint(s) in {self.position_unit or 'unstated units'}"
            + (f" ({', '.join(self.joint_names)})" if self.joint_names else ""),
            f"  sample time: median {np.median(dts) * 1e3:.4g} ms, "
            f"min {dts.min() * 1e3:.4g} ms, max {dts.max() * 1e3:.4g} ms" if len(dts) else "",
        ]
        for name, a in self.signals().items():
            a2 = a.reshape(len(self.t), -1)
            cols = ", ".join(f"[{lo:.4g}, {hi:.4g}]" for lo, hi in zip(a2.min(0), a2.max(0)))
            kind = " (Cartesian fx fy fz)" if name == "f" and self.f_kind == "wrench" else ""
            lines.append(f"  {name}{kind}: range {cols}")
        return "\n".join(line for line in lines if line)


def check_log(log: Log) -> Log:
    """Refuse a log that cannot be replayed: one :class:`LogError` line, what and where.

    Checks: at least 3 samples; every value finite (NaN/inf: signal, column, sample, time);
    time strictly increasing (the first sample where it is not); no gap longer than
    :data:`GAP_FACTOR` times the median interval (where, how long); the per-joint signals
    all have the log's joint count.
    """
    t = np.asarray(log.t, dtype=float)
    src = log.source
    if t.ndim != 1 or len(t) < 3:
        raise LogError(f"{src}: needs at least 3 samples, got {t.size}")
    n = len(t)
    bad = np.flatnonzero(~np.isfinite(t))
    if bad.size:
        raise LogError(f"{src}: time is not a number at sample {bad[0]}")
    for name, a in log.signals().items():
        a2 = np.asarray(a, dtype=float).reshape(n, -1) if np.size(a) % n == 0 else None
        if a2 is None or np.asarray(a).shape[0] != n:
            raise LogError(f"{src}: {name} has {np.asarray(a).shape[0]} samples, t has {n}")
        if name in ("v", "tau") or (name == "f" and log.f_kind == "joint"):
            if a2.shape[1] != log.n_joints:
                raise LogError(
                    f"{src}: {name} has {a2.shape[1]} columns but q has {log.n_joints} joints"
                )
        rows, cols = np.nonzero(~np.isfinite(a2))
        if rows.size:
            col = f"{name}{cols[0] + 1}" if a2.shape[1] > 1 or name != "f_d" else name
            raise LogError(
                f"{src}: {col} is NaN or infinite at sample {rows[0]} (t = {t[rows[0]]:.6g} s)"
            )
    d = np.diff(t)
    back = np.flatnonzero(d <= 0)
    if back.size:
        i = back[0] + 1
        raise LogError(
            f"{src}: time is not increasing at sample {i} "
            f"(t = {t[i]:.6g} s after {t[i - 1]:.6g} s)"
        )
    med = float(np.median(d))
    gaps = np.flatnonzero(d > GAP_FACTOR * med)
    if gaps.size:
        i = gaps[0]
        raise LogError(
            f"{src}: gap of {d[i]:.4g} s after t = {t[i]:.6g} s (sample {i}); "
            f"the median interval is {med:.4g} s"
        )
    return log


def check_against(log: Log, dof: int, position_unit: str, what: str) -> None:
    """Refuse a log whose joint count or position unit is not the plant's (``what`` names it)."""
    if log.n_joints != dof:
        raise LogError(
            f"{log.source}: the log has {log.n_joints} joint(s), {what} has {dof}"
        )
    if log.position_unit is not None and log.position_unit != position_unit:
        raise LogError(
            f"{log.source}: positions are in {log.position_unit}, {what} moves in {position_unit}"
        )


def _interp(t_new: np.ndarray, t: np.ndarray, a: np.ndarray) -> np.ndarray:
    a2 = a.reshape(len(t), -1)
    out = np.empty((len(t_new), a2.shape[1]))
    for j in range(a2.shape[1]):
        out[:, j] = np.interp(t_new, t, a2[:, j])
    return out.reshape((len(t_new),) + a.shape[1:])


def _hold(t_new: np.ndarray, t: np.ndarray, a: np.ndarray) -> np.ndarray:
    idx = np.searchsorted(t, t_new + 1e-9 * (t[1] - t[0]), side="right") - 1
    return a[np.clip(idx, 0, len(t) - 1)]


def resample(log: Log, dt: float) -> Log:
    """The log on the grid ``t_0 + k dt`` by the module's rule; velocities filled in."""
    check_log(log)
    t = np.asarray(log.t, dtype=float)
    d = np.diff(t)
    if np.all(np.abs(d - dt) <= 1e-6 * dt):
        out = dataclasses.replace(log, t=t0_grid(t[0], len(t), dt))
    else:
        n = int(np.floor((t[-1] - t[0]) / dt + 1e-9)) + 1
        grid = t0_grid(t[0], n, dt)
        out = dataclasses.replace(
            log,
            t=grid,
            q=_interp(grid, t, log.q),
            v=None if log.v is None else _interp(grid, t, log.v),
            tau=None if log.tau is None else _hold(grid, t, log.tau),
            f=None if log.f is None else _interp(grid, t, log.f),
            f_d=None if log.f_d is None else _interp(grid, t, log.f_d),
        )
        if n < 3:
            raise LogError(f"{log.source}: shorter than 3 samples of dt = {dt:g} s")
    if out.v is None:
        out.v = np.gradient(out.q, dt, axis=0)
    return out


def t0_grid(t0: float, n: int, dt: float) -> np.ndarray:
    return t0 + dt * np.arange(n)
