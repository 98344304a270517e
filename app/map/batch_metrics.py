"""The 1-DOF cells' metrics over whole (cells × samples) arrays, equal to the bit to those
of one trace at a time (:func:`app.experiments.exp1.lane_metrics` and
:func:`app.map.cells.contact_metrics`, which stay the definitions).

Each metric is the same numpy arithmetic on each row as the one-trace function does on its
1-D array: elementwise operations are exact per element, counts are integers, and every
mean is ``np.mean`` over a contiguous row of the same elements in the same order (numpy's
pairwise summation of a row does not depend on the other rows). Where the one-trace
function keeps a subset of a row whose length differs from cell to cell (the settled
samples of ``osc``), the rows are grouped by where that subset starts, and each group's
mean is taken over its own contiguous block.
"""

from __future__ import annotations

import numpy as np

from app.map.rules import RULES, T_RMS_FROM

#: ``app.metrics.saturation_reversals``'s ``max_gap``.
MAX_GAP = 50


def _rms_rows(x: np.ndarray) -> np.ndarray:
    """``app.metrics.rms`` of each row (NaN for rows of no samples)."""
    if x.shape[1] == 0:
        return np.full(x.shape[0], np.nan)
    return np.sqrt(np.mean(x * x, axis=1))  # x * x is a new C-contiguous array: rows whole


def _rms_suffixes(x: np.ndarray, start: np.ndarray) -> np.ndarray:
    """RMS of ``x[i, start[i]:]`` per row, NaN where that is empty; rows grouped by start."""
    out = np.full(x.shape[0], np.nan)
    for s in np.unique(start):
        if s >= x.shape[1]:
            continue
        rows = np.flatnonzero(start == s)
        out[rows] = _rms_rows(x[rows, s:])
    return out


def _reversals(tau: np.ndarray, sat: np.ndarray) -> np.ndarray:
    """``app.metrics.saturation_reversals`` per row: a saturated sample whose sign differs
    from that of the row's previous saturated sample, at most ``MAX_GAP + 1`` samples
    before it. Over the saturated samples only (flat indices, row by row)."""
    N, n = sat.shape
    idx = np.flatnonzero(sat)
    r, c = np.divmod(idx, n)
    sign = np.sign(tau.reshape(-1)[idx])
    flips = (r[1:] == r[:-1]) & (sign[1:] != sign[:-1]) & (np.diff(c) <= MAX_GAP + 1)
    return np.bincount(r[1:][flips], minlength=N).astype(float)


def _max_jumps(tau: np.ndarray, sat: np.ndarray) -> np.ndarray:
    """``app.metrics.max_transition_jump`` per row: the largest ``|τ(k+1) - τ(k)|`` with
    τ(k) saturated and τ(k+1) not (NaN if that jump is NaN), 0 without a transition."""
    N, n = sat.shape
    out = np.zeros(N)
    if n < 2:
        return out
    r, k = np.nonzero(sat[:, :-1] & ~sat[:, 1:])
    if r.size:
        jump = np.abs(tau[r, k + 1] - tau[r, k])
        best = np.full(N, -np.inf)
        np.maximum.at(best, r, jump)  # np.maximum keeps a NaN, as ndarray.max does
        out[np.unique(r)] = best[np.unique(r)]
    return out


def metrics_rows(t: np.ndarray, f: np.ndarray, f_d: np.ndarray, tau: np.ndarray,
                 F: np.ndarray, end: np.ndarray, dt: float) -> list[dict]:
    """Per row of ``f``, ``tau`` (N, n) (NaN from ``end[i]`` on where a row diverged), with
    ``f_d`` (n,) shared by the rows and ``F`` (N,): the dict ``lane_metrics`` (with
    ``t_switch = T_RMS_FROM``) then ``contact_metrics`` give that row's trace, same keys in
    the same order."""
    N, n = f.shape
    sat = np.abs(tau) >= (F * (1 - 1e-12))[:, None]
    fe = f - f_d[None, :]
    # app.metrics.force_metrics from t = 0, then rms_err over t >= T_RMS_FROM
    k_sw = int(np.count_nonzero(t < T_RMS_FROM - 1e-12))  # t is increasing
    want = f_d < 0.0
    n_want = int(np.count_nonzero(want))
    lost_count = np.count_nonzero(want[None, :] & (f >= 0.0), axis=1)
    lost = lost_count / n_want if n_want else np.full(N, np.nan)
    contact = f < 0.0
    cols = {
        "rms_err": _rms_rows(fe[:, k_sw:]),
        "lost": lost,
        # np.mean of a bool row is its count (exact in float64) over n, correctly rounded
        "sat": np.count_nonzero(sat, axis=1) / n if n else np.full(N, np.nan),
        "reversals": _reversals(tau, sat),
        "max_jump": _max_jumps(tau, sat),
        "peak_f": np.max(np.abs(f), axis=1) if n else np.full(N, np.nan),
        "rms_f": _rms_rows(f),
        "roughness": _rms_rows(np.diff(f, axis=1) / dt) if n > 1 else np.full(N, np.nan),
        "bounces": np.count_nonzero(contact[:, :-1] & ~contact[:, 1:], axis=1).astype(float),
        "diverged": (end < n).astype(float),
    }
    cols["lost_contact"], cols["osc"] = _contact_rows(t, f, fe, f_d, contact, want, lost_count)
    keys = list(cols)
    return [{k: float(cols[k][i]) for k in keys} for i in range(N)]


def _contact_rows(t, f, fe, f_d, contact, want, lost_count):
    """:func:`app.map.cells.contact_metrics` per row (``fe = f - f_d``; ``lost_count`` per row:
    the samples with contact wanted and ``f >= 0``, all of them)."""
    N, n = f.shape
    settle = RULES["settle_s"]
    if not np.any(want):
        return np.full(N, np.nan), np.full(N, np.nan)
    touched = contact.any(axis=1)
    k0 = np.where(touched, np.argmax(contact, axis=1), n)
    # From k0 = 0 on, that is all samples: lost_count over the samples wanted (> 0 here).
    lost_contact = lost_count / max(1, int(np.count_nonzero(want)))
    late = np.flatnonzero(touched & (k0 > 0))  # first contact later: from k0 on only
    if late.size:
        after = np.arange(n)[None, :] >= k0[late, None]
        wanted_after = want[None, :] & after
        lost_contact[late] = (np.count_nonzero(wanted_after & (f[late] >= 0.0), axis=1)
                              / np.maximum(1, np.count_nonzero(wanted_after, axis=1)))
    lost_contact = np.where(touched, lost_contact, 1.0)
    changes = np.r_[0, np.flatnonzero(np.diff(f_d) != 0.0) + 1]
    last_change = changes[np.searchsorted(changes, np.arange(t.size), side="right") - 1]
    shared = want & (t - t[last_change] >= settle - 1e-12)  # the part of "settled" all share
    idx = np.flatnonzero(shared)
    # The rest, t - t[k0] >= settle, holds from some sample on: a suffix of idx per row.
    e = fe[:, idx]
    k0c = np.minimum(k0, n - 1)
    start = np.full(N, idx.size)
    for s in np.unique(k0c[touched]):
        rows = np.flatnonzero(touched & (k0c == s))
        ok = t[idx] - t[s] >= settle - 1e-12
        start[rows] = int(np.argmax(ok)) if ok.any() else idx.size
    osc = _rms_suffixes(e, start)
    return lost_contact, np.where(touched, osc, np.nan)
