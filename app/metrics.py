"""Numbers that summarise a closed-loop trace, for the tables of Experiments I-IV.

Every function takes plain 1-D arrays (one lane, one joint) so it can be checked on tiny
hand-made inputs; :func:`force_metrics` bundles them for a :class:`app.run.loop.Trace`.
Sign convention (docs/errata.md): ``f < 0`` is contact, ``f >= 0`` no contact.
"""

from __future__ import annotations

import math

import numpy as np


def _flat(x) -> np.ndarray:
    a = np.asarray(x)
    return a.reshape(a.shape[0]) if a.ndim == 2 and a.shape[1] == 1 else a.reshape(-1)


def rms(x) -> float:
    """Root mean square of ``x`` (NaN for an empty input)."""
    x = np.asarray(x, dtype=float)
    return float(np.sqrt(np.mean(x * x))) if x.size else math.nan


def rms_force_error(t, f, f_d, t_from: float) -> float:
    """RMS of ``f - f_d`` [N] over samples with ``t >= t_from`` (e.g. after the first switch)."""
    t, f, f_d = _flat(t), _flat(f), _flat(f_d)
    m = t >= t_from - 1e-12
    return rms((f - f_d)[m])


def contact_lost_fraction(f, f_d, mask=None) -> float:
    """Fraction of samples with ``f_d < 0`` (contact wanted) at which ``f >= 0`` (no contact).

    ``mask`` (bool) restricts the samples considered. NaN if contact is never wanted.
    """
    f, f_d = _flat(f), _flat(f_d)
    want = f_d < 0.0
    if mask is not None:
        want &= _flat(mask).astype(bool)
    n = int(np.count_nonzero(want))
    return float(np.count_nonzero(want & (f >= 0.0)) / n) if n else math.nan


def saturation_fraction(saturated) -> float:
    """Fraction of samples at which ``|τ| = F``."""
    s = _flat(saturated).astype(bool)
    return float(np.mean(s)) if s.size else math.nan


def saturation_reversals(tau, saturated, max_gap: int = 50) -> int:
    """Number of switches between +F and -F saturation.

    A reversal is a saturated sample whose sign differs from the previous saturated
    sample's, with at most ``max_gap`` unsaturated samples between them (50 samples =
    50 ms at 1 kHz): the "positive and negative saturation repeatedly occur one after the
    other" of Sec. II, not a slow return through the sliding mode.
    """
    tau, s = _flat(tau), _flat(saturated).astype(bool)
    idx = np.flatnonzero(s)
    if idx.size < 2:
        return 0
    sign = np.sign(tau[idx])
    flips = (sign[1:] != sign[:-1]) & (np.diff(idx) <= max_gap + 1)
    return int(np.count_nonzero(flips))


def reaching_to_sliding_jumps(tau, saturated) -> np.ndarray:
    """``|τ(k+1) - τ(k)|`` [N] at every k with τ(k) saturated and τ(k+1) not (Fig. 6's circles)."""
    tau, s = _flat(tau), _flat(saturated).astype(bool)
    k = np.flatnonzero(s[:-1] & ~s[1:])
    return np.abs(tau[k + 1] - tau[k])


def max_transition_jump(tau, saturated) -> float:
    """Largest :func:`reaching_to_sliding_jumps` [N]; 0 if there is no transition."""
    j = reaching_to_sliding_jumps(tau, saturated)
    return float(j.max()) if j.size else 0.0


def peak_abs(x) -> float:
    """``max |x|``."""
    x = _flat(x)
    return float(np.max(np.abs(x))) if x.size else math.nan


def roughness(f, dt: float) -> float:
    """RMS of the force rate ``∇f / dt`` [N/s]: how rough the force feels."""
    f = _flat(f).astype(float)
    if f.size < 2:
        return math.nan
    return rms(np.diff(f) / dt)


def first_contact_index(f) -> int | None:
    """Index of the first sample with ``f < 0``, or None."""
    k = np.flatnonzero(_flat(f) < 0.0)
    return int(k[0]) if k.size else None


def bounce_count(f) -> int:
    """Number of contact -> no-contact transitions (``f < 0`` then ``f >= 0``)."""
    c = _flat(f) < 0.0
    return int(np.count_nonzero(c[:-1] & ~c[1:]))


def force_metrics(tr, t_from: float = 0.0, dt: float | None = None) -> dict[str, float]:
    """The standard metrics of one 1-DOF (or one joint of a) trace, from ``t_from`` on.

    Keys: ``rms_err`` [N], ``lost`` (fraction), ``sat`` (fraction), ``reversals``,
    ``max_jump`` [N], ``peak_f`` [N], ``rms_f`` [N], ``roughness`` [N/s], ``bounces``.
    """
    t = _flat(tr.t)
    dt = dt if dt is not None else (float(t[1] - t[0]) if t.size > 1 else 1e-3)
    m = t >= t_from - 1e-12
    f, f_d, tau, sat = _flat(tr.f)[m], _flat(tr.f_d)[m], _flat(tr.tau)[m], _flat(tr.saturated)[m]
    return {
        "rms_err": rms(f - f_d),
        "lost": contact_lost_fraction(f, f_d),
        "sat": saturation_fraction(sat),
        "reversals": float(saturation_reversals(tau, sat)),
        "max_jump": max_transition_jump(tau, sat),
        "peak_f": peak_abs(f),
        "rms_f": rms(f),
        "roughness": roughness(f, dt),
        "bounces": float(bounce_count(f)),
    }


__all__ = [
    "bounce_count",
    "contact_lost_fraction",
    "first_contact_index",
    "force_metrics",
    "max_transition_jump",
    "peak_abs",
    "reaching_to_sliding_jumps",
    "rms",
    "rms_force_error",
    "roughness",
    "saturation_fraction",
    "saturation_reversals",
]
