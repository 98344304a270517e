"""The 1-DOF closed loop for N lanes at once, each lane with its own parameters (numba).

One compiled loop over lanes (``prange``, or a plain loop inside a worker process) runs,
per lane and sample, exactly the arithmetic of :func:`app.run.fast1dof.run_fused` and of the
per-call path of :func:`app.experiments.common.run_1dof`:

1. ``p(k)`` and the sensor reading ``f(k)`` are the plant's after the previous sample;
2. the virtual object (40): ``v_d = c_a v_d - c_b (f - f_d)``, ``p_d += T v_d``;
3. the servo: (36a)-(36e) with (31)-(34) for the PSMC2 family, or the saturated PID (7);
4. the rigid joint (5) with friction solved implicitly by relation (4)
   (``v⁺ = (q ∓ h F_c)/(M + h c)`` or exactly 0), ``substeps`` times per sample as
   ``Joint1DOF._step_rigid``; then the environment (Wall, RubberSheet, NoContact), the
   hand's capped spring-damper and the force sensor (noise, first- or second-order
   low-pass) at the new state.

**One source of parameters.** :func:`pack` reads every coefficient from the lane's own
objects: the servo's ``_scalar`` tuple, the admittance's ``_scalar``, the plant's ``_c``
and ``substeps``, the environment's and the hand's frozen parameters, the sensor's filter
coefficients, state and delay line; the sensor's Gaussian noise is drawn from a copy of its own
``random.Random`` in the order it would draw it. The same floating-point operations run in
the same order (no ``fastmath``), so each lane's trace equals ``run_1dof``'s to the last
bit on this machine (``tests/test_batch1dof.py``).

**Divergence** is tested as ``Joint1DOF.is_finite`` does, every ``check_every`` samples;
a lane that fails stops there and, as ``run_1dof(on_diverge="stop")``, its trace is NaN
from the first sample of that chunk on.

**Where it applies** (:func:`batch_reason` says why not otherwise): a
:class:`~plants.joint1dof.Joint1DOF` with a rigid joint (any substep count), an
environment of exactly the types ``Wall``, ``RubberSheet`` or ``NoContact``, any sensor and
hand; a servo of the PSMC2 or SPID family with the library's ``step_scalar`` and scalar
gains; a one-DOF :class:`~controllers.Admittance`. The lane objects are read, not advanced.
"""

from __future__ import annotations

import dataclasses
import math
import random
import sys
import time
from typing import Sequence

import numpy as np
from numba import njit, prange

import app.run.control_laws_jit
import plants.coulomb
import plants.joint1dof_laws
from app.run.control_laws_jit import psmc2_step, spid_step, virtual_object
from app.run.loop import Lane, Trace
from controllers import PSMC2, SPID, Admittance
from plants import numba_cache
from plants.contact import NoContact, RubberSheet, Wall
from plants.hand import BackAndForth
from plants.joint1dof import Joint1DOF
from plants.joint1dof_laws import contact_force, coulomb_step, hand_force

__all__ = [
    "EXTRA",
    "Batch",
    "batch_reason",
    "pack",
    "pack_hand",
    "pack_lane",
    "run_batch",
    "run_lanes",
    "warm_up",
]

# -- coefficient columns of C (N, NC) ------------------------------------------------------
(SPIDF, CS, C1, C2, C3, DD, MT2, HT, JT2, E1, BD, FF, TS, BT, KP, LI,  # servo
 CA, CB, TA,  # virtual object (40)
 MASS, HH, HB, DEN, NSUB, PLIM, VLIM,  # joint (5) + relation (4)
 KS, DS, SURF, C3E, EXP,  # environment
 HON, KH, DH, CAP, CEN,  # hand
 IDEAL, SD, ORD, F0, F1, F2, FA1, FA2, DLY) = range(45)  # sensor
NC = 45
# -- state columns of S (N, NS) ------------------------------------------------------------
(SA1, SA2, SA3, SPD1, SPD2, SE1, SE2, SINT, SSIG, SPD, SVD, SP, SV, SFE, SFH, SFM,
 SY, SZ1, SZ2, SDP) = range(20)
NS = 20


@njit(inline="always", error_model="numpy")
def _lane(i, C, S, fd, fd_row, hoff, h_row, noise, z_row, DB, OP, OPD, OTAU, OF, OSIG, OX, END,
          check_every):
    """Run lane ``i`` over all samples; record into the O* arrays whose width is > 0 (``OX``:
    p_link, f_env and f_hand before each sample's step, :data:`EXTRA`)."""
    n = fd.shape[1]
    c = C[i]
    spid = c[SPIDF] != 0.0
    Cs, C1_, C2_, C3_, D = c[CS], c[C1], c[C2], c[C3], c[DD]
    M_T2, H_T, J_T2, E1_, Bd, F, T_s = c[MT2], c[HT], c[JT2], c[E1], c[BD], c[FF], c[TS]
    B_T, Kp, Li = c[BT], c[KP], c[LI]
    ca, cb, T_a = c[CA], c[CB], c[TA]
    M, h, hb, den = c[MASS], c[HH], c[HB], c[DEN]
    nsub = int(c[NSUB])
    plim, vlim = c[PLIM], c[VLIM]
    ks, ds, surface, c3, ex = c[KS], c[DS], c[SURF], c[C3E], c[EXP]
    hand = c[HON] != 0.0
    Kh, Dh, cap, center = c[KH], c[DH], c[CAP], c[CEN]
    ideal = c[IDEAL] != 0.0
    sd, order = c[SD], int(c[ORD])
    b0, b1, b2, a1f, a2f = c[F0], c[F1], c[F2], c[FA1], c[FA2]
    dly = int(c[DLY])
    s = S[i]
    a1, a2, a3, pd1, pd2, e1, e2 = s[SA1], s[SA2], s[SA3], s[SPD1], s[SPD2], s[SE1], s[SE2]
    integral, sigma, p_d, v_d = s[SINT], s[SSIG], s[SPD], s[SVD]
    p, v, fe, fh, fm = s[SP], s[SV], s[SFE], s[SFH], s[SFM]
    sy, z1, z2 = s[SY], s[SZ1], s[SZ2]
    dp = int(s[SDP])
    fr, hr, zr = fd_row[i], h_row[i], z_row[i]
    rec_p, rec_pd, rec_tau = OP.shape[1] > 0, OPD.shape[1] > 0, OTAU.shape[1] > 0
    rec_f, rec_sig, rec_x = OF.shape[1] > 0, OSIG.shape[1] > 0, OX.shape[2] > 0
    target = center
    chunk = max(1, check_every)
    end = n
    for k0 in range(0, n, chunk):
        k1 = min(n, k0 + chunk)
        for k in range(k0, k1):
            if hand:
                target = center + hoff[hr, k]
            if rec_x:  # rigid: the link is where the servo is
                OX[0, i, k] = p
                OX[1, i, k] = fe
                OX[2, i, k] = fh
            # (40): the virtual object, with f(k) = fm, p(k) = p
            p_d, v_d = virtual_object(ca, cb, T_a, p_d, v_d, fm, fd[fr, k])
            e = p_d - p
            if spid:  # (7), clipped
                tau, integral, _ = spid_step(M_T2, B_T, Kp, Li, F, T_s, pd1, pd2, e1, integral,
                                             p_d, e)
                sigma = e
            else:  # (36a)-(36e)
                tau, a, sigma, _ = psmc2_step(Cs, C1_, C2_, C3_, D, M_T2, H_T, J_T2, E1_, Bd, F,
                                              T_s, a1, a2, a3, pd1, pd2, e1, e2, p_d, e)
                a3 = a2
                a2 = a1
                a1 = a
                e2 = e1
            pd2 = pd1
            pd1 = p_d
            e1 = e
            if rec_p:
                OP[i, k] = p
            if rec_pd:
                OPD[i, k] = p_d
            if rec_tau:
                OTAU[i, k] = tau
            if rec_f:
                OF[i, k] = fm
            if rec_sig:
                OSIG[i, k] = sigma
            # (5) over one sample in nsub substeps, friction by relation (4)
            for j in range(nsub):
                if j > 0:
                    fe = contact_force(surface, p, v, c3, ex, ks, ds)
                u = tau - fe
                if hand:
                    u += hand_force(Kh, Dh, cap, target, p, v)
                v = coulomb_step(M, v, h, u, hb, den)
                p = p + h * v
            fe = contact_force(surface, p, v, c3, ex, ks, ds)
            if hand:
                fh = -hand_force(Kh, Dh, cap, target, p, v)
                f = fe + fh
            else:
                fh = 0.0
                f = fe
            if ideal:
                fm = f
            else:  # plants.sensor.ForceSensor.measure_scalar
                xs = f + sd * noise[zr, k] if sd > 0.0 else f
                if order == 0:
                    y = xs
                elif order == 1:
                    y = sy + b0 * (xs - sy)
                else:
                    y = b0 * xs + z1
                    z1 = b1 * xs - a1f * y + z2
                    z2 = b2 * xs - a2f * y
                sy = y
                if dly > 0:  # the delay line: out the value of k - dly, in this one
                    fm = DB[i, dp]
                    DB[i, dp] = y
                    dp += 1
                    if dp == dly:
                        dp = 0
                else:
                    fm = y
        # Joint1DOF.is_finite (rigid: the link is the servo side)
        if not (math.isfinite(p) and math.isfinite(v) and abs(p) < plim and abs(v) < vlim):
            end = k0
            break
    s[SA1], s[SA2], s[SA3], s[SPD1], s[SPD2], s[SE1], s[SE2] = a1, a2, a3, pd1, pd2, e1, e2
    s[SINT], s[SSIG], s[SPD], s[SVD] = integral, sigma, p_d, v_d
    s[SP], s[SV], s[SFE], s[SFH], s[SFM] = p, v, fe, fh, fm
    s[SY], s[SZ1], s[SZ2] = sy, z1, z2
    s[SDP] = dp
    END[i] = end


@njit(cache=True, error_model="numpy")
def _run_serial(C, S, fd, fd_row, hoff, h_row, noise, z_row, DB, OP, OPD, OTAU, OF, OSIG,
                OX, END, check_every):
    for i in range(C.shape[0]):
        _lane(i, C, S, fd, fd_row, hoff, h_row, noise, z_row, DB, OP, OPD, OTAU, OF, OSIG, OX,
              END, check_every)


@njit(cache=True, parallel=True, error_model="numpy")
def _run_parallel(C, S, fd, fd_row, hoff, h_row, noise, z_row, DB, OP, OPD, OTAU, OF, OSIG,
                  OX, END, check_every):
    for i in prange(C.shape[0]):
        _lane(i, C, S, fd, fd_row, hoff, h_row, noise, z_row, DB, OP, OPD, OTAU, OF, OSIG, OX,
              END, check_every)


# numba's cache checks only this file; the kernels compile the helpers of
# app.run.control_laws_jit, plants.joint1dof_laws and plants.coulomb in, so a change there
# must make their cache stale too (plants/numba_cache.py).
numba_cache.depends_on(numba_cache.kernels_of(sys.modules[__name__]), app.run.control_laws_jit,
                        plants.joint1dof_laws, plants.coulomb)


# -- packing lanes -------------------------------------------------------------------------
def batch_reason(lane: Lane) -> str | None:
    """``None`` if the batched kernel can run ``lane``, else a one-line reason why not."""
    servo, adm, plant = lane.servo, lane.admittance, lane.plant
    if type(plant) is not Joint1DOF:
        return f"plant is a {type(plant).__name__}, not a Joint1DOF"
    if plant.params.elastic:
        return "elastic joint (two masses) is not in the batched kernel"
    if type(plant.environment) not in (Wall, RubberSheet, NoContact):
        return f"environment {type(plant.environment).__name__} is not in the batched kernel"
    family = PSMC2 if isinstance(servo, PSMC2) else SPID if isinstance(servo, SPID) else None
    if family is None:
        return f"servo {type(servo).__name__} is neither of the PSMC2 nor of the SPID family"
    if type(servo).step_scalar is not family.step_scalar:
        return f"{type(servo).__name__} overrides step_scalar"
    if servo.dof != 1 or getattr(servo, "_scalar", None) is None:
        return "servo gains are not scalar (dof = 1, Python floats)"
    if not isinstance(adm, Admittance) or type(adm).step_scalar is not Admittance.step_scalar:
        return "admittance is not a controllers.Admittance"
    if adm.dof != 1:
        return "admittance is not one-DOF"
    if getattr(adm, "has_position_limits", False) or getattr(adm, "has_speed_limit", False):
        return "admittance has limits on its state (the kernel runs the paper's (40) only)"
    return None


@dataclasses.dataclass
class Batch:
    """Packed lanes: coefficients ``C`` (N, NC), state ``S`` (N, NS) and the shared rows
    of f_d, hand-target offsets and sensor noise each lane reads (``*_row`` (N,) int)."""

    C: np.ndarray
    S: np.ndarray
    fd: np.ndarray
    fd_row: np.ndarray
    hoff: np.ndarray
    h_row: np.ndarray
    noise: np.ndarray
    z_row: np.ndarray
    names: list
    F: np.ndarray  #: effective F per lane [N] (for ``saturated``)
    #: The sensors' delay lines (N, max delay), oldest first from the ring position in
    #: ``S[:, SDP]``; None when no lane has a delay.
    db: np.ndarray | None = None

    @property
    def lanes(self) -> int:
        return self.C.shape[0]

    @property
    def samples(self) -> int:
        return self.fd.shape[1]


def _servo_columns(servo) -> list[float]:
    col = [0.0] * 16
    if isinstance(servo, SPID):
        M_T2, B_T, K, L, F = servo.scalar_coefficients
        col[SPIDF], col[MT2], col[BT], col[KP], col[LI], col[FF] = 1.0, M_T2, B_T, K, L, F
        col[TS] = servo.dt
    else:
        (col[CS], col[C1], col[C2], col[C3], col[DD], col[MT2], col[HT], col[JT2], col[E1],
         col[BD], col[FF]) = servo.scalar_coefficients
        col[TS] = servo.T2
    return col


def _servo_state(servo, adm) -> list[float]:
    st = [0.0] * 11
    if isinstance(servo, SPID):
        st[SPD1], st[SPD2], st[SE1], st[SINT] = servo.scalar_state
    else:
        st[SA1], st[SA2], st[SA3], st[SPD1], st[SPD2], st[SE1], st[SE2] = servo.scalar_state
    st[SSIG] = getattr(servo, "sigma_scalar", 0.0)
    st[SPD], st[SVD] = adm.scalar_state
    return st


def _env_columns(env) -> tuple[float, float, float, float, float]:
    if type(env) is Wall:
        return env.stiffness, env.damping, env.surface, 0.0, 1.0
    if type(env) is RubberSheet:
        return env.c1, env.damping, env.surface, env.c3, env.exponent
    return 0.0, 0.0, -math.inf, 0.0, 1.0


class _Rows:
    """Distinct rows of a shared (R, n) table, keyed so equal inputs share one row."""

    def __init__(self, n: int) -> None:
        self.n, self.keys, self.rows = n, {}, []

    def index(self, key, make) -> int:
        if key not in self.keys:
            self.keys[key] = len(self.rows)
            self.rows.append(np.asarray(make(), dtype=float).reshape(self.n))
        return self.keys[key]

    def table(self) -> np.ndarray:
        return np.stack(self.rows) if self.rows else np.zeros((1, self.n))


def _offsets(motion, times: Sequence[float]):
    """Hand targets of ``motion`` minus the centre, as the kernel adds them back: for a
    :class:`BackAndForth` the same target with ``center = 0`` (so ``center + offset`` is
    the target to the bit), else the targets themselves with centre 0."""
    if type(motion) is BackAndForth:
        m0 = dataclasses.replace(motion, center=0.0)
        key = ("baf", m0.amplitude, m0.frequency, m0.fade_in)
        return key, motion.center, lambda: [m0.target(t) for t in times]
    return ("obj", id(motion)), 0.0, lambda: [float(motion.target(t)) for t in times]


def pack_lane(c: np.ndarray, s: np.ndarray, servo, adm, plant) -> None:
    """Fill one lane's coefficient row ``c`` (NC,) and state row ``s`` (NS,) from its objects
    (for which :func:`batch_reason` is None): servo, virtual object, joint, environment and
    sensor (the delay length; not the delay line's readings, nor the rows of f_d, hand
    offsets and noise, nor the hand: :func:`pack_hand`)."""
    c[:16] = _servo_columns(servo)
    c[CA], c[CB] = adm.scalar_coefficients
    c[TA] = adm.dt
    c[MASS], c[HH], c[HB], c[DEN] = plant.scalar_coefficients[:4]
    c[NSUB] = plant.substeps
    c[PLIM], c[VLIM] = plant.params.position_limit, plant.params.speed_limit
    c[KS], c[DS], c[SURF], c[C3E], c[EXP] = _env_columns(plant.environment)
    sensor = plant.sensor
    c[IDEAL] = 1.0 if plant.ideal_sensor else 0.0
    if not plant.ideal_sensor:
        c[SD] = sensor.params.noise_std
        coeffs = sensor.filter_coefficients
        if coeffs is None:
            c[ORD] = 0.0
        elif len(coeffs) == 1:
            c[ORD], c[F0] = 1.0, coeffs[0]
        else:
            c[ORD] = 2.0
            c[F0], c[F1], c[F2], c[FA1], c[FA2] = coeffs
        s[SY], s[SZ1], s[SZ2] = sensor.filter_state
        c[DLY] = float(getattr(sensor.params, "delay", 0))
    s[:11] = _servo_state(servo, adm)
    s[SP], s[SV] = plant.scalar_state
    s[SFE], s[SFH], s[SFM] = plant.f_env, plant.f_hand, plant.f_measured


def pack_hand(c: np.ndarray, hand, center: float) -> None:
    """Switch the hand on in the coefficient row ``c``: its spring-damper and cap, and the
    ``center`` that the lane's row of offsets is added to (the target is their sum)."""
    hp = hand.params
    c[HON], c[KH], c[DH], c[CAP], c[CEN] = 1.0, hp.stiffness, hp.damping, hp.max_force, center


def pack(
    lanes: Sequence[Lane],
    duration: float,
    dt: float = 1e-3,
    hand_motion=None,
    f_d: Sequence[float] | None = None,
    reset: bool = True,
) -> Batch:
    """Read ``lanes`` into a :class:`Batch` for ``duration`` seconds of sampling ``dt``.

    Args:
        lanes: lanes for which :func:`batch_reason` is None, placed by the caller with
            ``plant.reset`` (as for ``run_1dof``).
        hand_motion: one object with ``target(t)`` for every lane (as ``run_1dof``), a
            sequence of them (one per lane, None for none), or None.
        f_d: ``f_d(k)`` [N] per sample shared by all lanes; None evaluates each lane's
            ``f_d(t)`` (lanes sharing one schedule object share the evaluation).
        reset: ``Lane.reset()`` first, as ``run_1dof(reset=True)`` does.
    """
    n = int(round(duration / dt))
    times = [k * dt for k in range(n)]
    lanes = list(lanes)
    motions = (list(hand_motion) if isinstance(hand_motion, (list, tuple))
               else [hand_motion] * len(lanes))
    if len(motions) != len(lanes):
        raise ValueError(f"{len(motions)} hand motions for {len(lanes)} lanes")
    N = len(lanes)
    C = np.zeros((N, NC))
    S = np.zeros((N, NS))
    fd_rows, h_rows, z_rows = _Rows(n), _Rows(n), _Rows(n)
    fd_row = np.zeros(N, np.int64)
    h_row = np.zeros(N, np.int64)
    z_row = np.zeros(N, np.int64)
    F = np.zeros(N)
    delays = [int(getattr(lane.plant.sensor.params, "delay", 0)) for lane in lanes]
    db = np.zeros((N, max(delays))) if max(delays, default=0) > 0 else None
    shared_fd = None
    if f_d is not None:
        shared_fd = np.asarray(f_d, dtype=float).reshape(-1)
        if shared_fd.size != n:
            raise ValueError(f"f_d has {shared_fd.size} samples, the run has {n}")
    for i, (lane, motion) in enumerate(zip(lanes, motions)):
        why = batch_reason(lane)
        if why is not None:
            raise ValueError(f"lane {lane.name!r} cannot run batched: {why}")
        if reset:
            lane.reset()
        servo, adm, plant = lane.servo, lane.admittance, lane.plant
        if abs(servo.dt - dt) > 1e-15 or abs(adm.dt - dt) > 1e-15 or abs(plant.dt - dt) > 1e-15:
            raise ValueError(f"lane {lane.name!r}: servo, admittance and plant dt must be {dt:g}")
        pack_lane(C[i], S[i], servo, adm, plant)
        F[i] = float(np.asarray(servo.effective_gains.F).reshape(-1)[0])
        hand_obj = plant.hand
        if hand_obj is not None and (motion is not None or plant.hand_target is not None):
            if motion is not None:
                key, center, make = _offsets(motion, times)
                h_row[i] = h_rows.index(key, make)
            else:
                center = plant.hand_target
                h_row[i] = h_rows.index(("const",), lambda: np.zeros(n))
            pack_hand(C[i], hand_obj, center)
        sensor = plant.sensor
        if delays[i]:
            db[i, :delays[i]] = list(sensor.delay_line)
        if not plant.ideal_sensor and sensor.params.noise_std > 0.0:
            state = sensor.rng.getstate()

            def draw(state=state):
                rng = random.Random()
                rng.setstate(state)
                return [rng.gauss(0.0, 1.0) for _ in range(n)]

            z_row[i] = z_rows.index(state, draw)
        if shared_fd is not None:
            fd_row[i] = fd_rows.index(("shared",), lambda: shared_fd)
        else:
            fd_row[i] = fd_rows.index(("obj", id(lane.f_d)),
                                      lambda f=lane.f_d: [float(f(t)) for t in times])
    return Batch(C, S, fd_rows.table(), fd_row, h_rows.table(), h_row, z_rows.table(), z_row,
                 [lane.name for lane in lanes], F, db)


SIGNALS = ("p", "p_d", "tau", "f", "sigma")
#: What else a run can record, before each sample's step (as ``run_1dof(record_extra=True)``).
EXTRA = ("p_link", "f_env", "f_hand")


def run_batch(
    batch: Batch,
    record: Sequence[str] = SIGNALS,
    parallel: bool = True,
    check_every: int = 50,
    fill_nan: bool = True,
) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """Run every lane of ``batch`` to the end (or its divergence); ``batch.S`` is advanced.

    Args:
        record: which of ``p, p_d, tau, f, sigma`` (and of :data:`EXTRA`) to record, each as
            an (N, n) array.
        parallel: ``prange`` over lanes (numba threads); False runs them one after another
            (for worker processes, which are the parallelism themselves).
        check_every: test the plant for divergence every this many samples (as run_1dof).
        fill_nan: NaN from ``end[i]`` on for a lane that diverged; False keeps what its last
            chunk recorded (up to ``end[i] + check_every``), the rest is undefined.

    Returns:
        ``(signals, end)``: the recorded arrays, NaN from ``end[i]`` on for a lane that
        diverged, and ``end`` (N,), the first sample of the chunk at whose end a lane had
        diverged (n if it did not diverge).
    """
    bad = set(record) - set(SIGNALS) - set(EXTRA)
    if bad:
        raise ValueError(f"cannot record {sorted(bad)}; choose from "
                         f"{', '.join(SIGNALS + EXTRA)}")
    N, n = batch.lanes, batch.samples
    out = {s: np.empty((N, n)) if s in record else np.empty((N, 0)) for s in SIGNALS}
    ox = np.empty((3, N, n if set(record) & set(EXTRA) else 0))
    end = np.zeros(N, np.int64)
    kernel = _run_parallel if parallel else _run_serial
    if batch.db is None:
        batch.db = np.zeros((N, 1))
    kernel(batch.C, batch.S, batch.fd, batch.fd_row, batch.hoff, batch.h_row, batch.noise,
           batch.z_row, batch.db, out["p"], out["p_d"], out["tau"], out["f"], out["sigma"], ox,
           end, int(check_every))
    out.update(zip(EXTRA, ox))
    signals = {s: out[s] for s in record}
    for i in np.flatnonzero(end < n) if fill_nan else ():
        for arr in signals.values():
            arr[i, end[i]:] = math.nan
    return signals, end


def run_lanes(
    lanes: Sequence[Lane],
    duration: float,
    dt: float = 1e-3,
    hand_motion=None,
    reset: bool = True,
    check_every: int = 50,
    parallel: bool = True,
) -> list[Trace]:
    """:func:`app.experiments.common.run_1dof` with ``on_diverge="stop"``, batched.

    Returns the same :class:`~app.run.loop.Trace` per lane (``extra["diverged_at"]`` set for a
    lane that diverged, whose ``lane.diverged`` becomes True). The lane objects' states are
    not advanced.
    """
    batch = pack(lanes, duration, dt, hand_motion, reset=reset)
    sig, end = run_batch(batch, SIGNALS, parallel, check_every)
    n = batch.samples
    t = np.arange(n) * dt
    t_list = [k * dt for k in range(n)]
    traces = []
    for i, lane in enumerate(lanes):
        tau = sig["tau"][i].reshape(n, 1)
        extra = {}
        if end[i] < n:
            lane.diverged = True
            extra["diverged_at"] = t_list[end[i]]
        traces.append(Trace(
            name=lane.name, t=t, p=sig["p"][i].reshape(n, 1), p_d=sig["p_d"][i].reshape(n, 1),
            tau=tau, f=sig["f"][i].reshape(n, 1),
            f_d=batch.fd[batch.fd_row[i]].reshape(n, 1).copy(),
            sigma=sig["sigma"][i].reshape(n, 1),
            saturated=np.abs(tau) >= batch.F[i] * (1 - 1e-12), extra=extra))
    return traces


#: Rough CPU seconds to compile these kernels on a cold cache (app/run/warm.py).
WARM_UP_COLD_S = 10.0


def warm_up(parallel: bool = True) -> float:
    """Compile (or load from numba's cache) the kernels with the types they are called
    with: the serial one, and the ``prange`` one unless ``parallel`` is False (a worker
    process needs only the serial one, and is spared numba's thread pool). Returns the
    seconds taken."""
    t0 = time.perf_counter()
    C = np.zeros((2, NC))
    C[:, CA], C[:, TA], C[:, MASS], C[:, HH], C[:, DEN], C[:, NSUB] = 1.0, 1e-3, 1.0, 1e-3, 1.0, 1
    C[:, DD], C[:, FF], C[:, PLIM], C[:, VLIM], C[:, IDEAL] = 1.0, 1.0, 1.0, 1.0, 1.0
    C[:, SURF] = -math.inf
    rows = np.zeros((2, 4))
    idx = np.zeros(2, np.int64)
    for kernel in (_run_serial, _run_parallel) if parallel else (_run_serial,):
        out = [np.empty((2, 4)), np.empty((2, 0)), np.empty((2, 4)), np.empty((2, 4)),
               np.empty((2, 0))]
        kernel(C, np.zeros((2, NS)), rows, idx, rows, idx, rows, idx, np.zeros((2, 1)), *out,
               np.empty((3, 2, 4)), np.zeros(2, np.int64), 50)
    return time.perf_counter() - t0
