"""The fused 1-DOF closed loop: one lane in one compiled call, every law inlined.

:func:`app.experiments.common.run_1dof` steps a lane with five calls per sample
(``plant.position_scalar``, ``plant.measured_force_scalar``, ``admittance.step_scalar``,
``servo.step_scalar``, ``plant.step_scalar``); the calls, not the arithmetic, are most of
the cost. :func:`run_fused` runs the same samples as one lane of the compiled batch of
:mod:`app.run.batch1dof`, whose laws are written once (the servo and the virtual object in
:mod:`app.run.control_laws_jit`, the joint's in :mod:`plants.joint1dof_laws`):

1. ``p(k)`` and ``f(k)`` are the plant's state after the previous sample;
2. the virtual object (40): ``v_d = c_a v_d - c_b (f - f_d)``, ``p_d += T v_d``;
3. the servo: (36a)-(36e) with the coefficients (31)-(34) for the PSMC2 family, or the
   saturated PID (7) for SPID, in exactly the arithmetic of their ``step_scalar``;
4. the rigid joint (5) over one sample with friction solved implicitly by relation (4)
   (``v⁺ = (q ∓ h F_c)/(M + h c)`` or 0), then the environment's force at the new state
   (Wall, RubberSheet or NoContact), the hand's capped spring-damper force and the sensor
   reading (its noise drawn from the sensor's own generator, its filter and delay line).

**One source of parameters.** Nothing is recomputed here: :func:`app.run.batch1dof.pack_lane`
reads the servo's ``scalar_coefficients``, the admittance's, the plant's, the environment's,
the hand's and the sensor's own numbers. The same floating-point operations run in the same
order, so the traces equal the per-call path's to the last bit (``tests/test_fast1dof.py``).

**State.** The servo (``scalar_state``, ``sigma_scalar``), the admittance (``scalar_state``),
the plant (``scalar_state``, ``f_env``, ``f_hand``, ``f_measured``, ``hand_target``) and the
sensor (``filter_state``, ``reading``, ``delay_line``, its generator ``rng`` advanced by the
samples run) are written back at the end of the run, so they hold exactly what the per-call
path leaves, and a run can be continued by either path. (Like ``step_scalar`` itself, the
kernel does not touch the servo's and the admittance's *array* state, ``servo.a1`` ... /
``admittance.p_d``; ``Lane.reset`` re-synchronises both.)

**Where it applies** (:func:`fused_reason` says why not otherwise; the caller then uses
the per-call path): a :class:`~plants.joint1dof.Joint1DOF` with a rigid joint and one
substep per sample, an environment of exactly the types ``Wall``, ``RubberSheet`` or
``NoContact``, any sensor and hand; a servo of the PSMC2 or SPID family whose
``step_scalar`` is the library's, with scalar gains and ``dof = 1``; an
:class:`~controllers.Admittance` with ``dof = 1`` and no limits on its state.

One documented corner: for a ``RubberSheet`` with ``c3 = 0`` and a hand, the plant
evaluates ``0·x^n + c1 x`` and the kernel ``c1 x`` (the hand-less plant does the same as
the kernel); the two differ only if ``x^n`` overflows, i.e. never before divergence.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from app.run import batch1dof
from app.run.batch1dof import (
    EXTRA,
    NC,
    NS,
    SA1,
    SA2,
    SA3,
    SDP,
    SE1,
    SE2,
    SFE,
    SFH,
    SFM,
    SIGNALS,
    SINT,
    SP,
    SPD,
    SPD1,
    SPD2,
    SSIG,
    SV,
    SVD,
    SY,
    SZ1,
    SZ2,
    Batch,
    pack_hand,
    pack_lane,
)
from controllers import PSMC2, SPID, Admittance
from plants.contact import NoContact, RubberSheet, Wall
from plants.joint1dof import Joint1DOF

__all__ = ["fused_reason", "run_fused"]


def fused_reason(servo, admittance, plant) -> str | None:
    """``None`` if :func:`run_fused` can run this lane, else a one-line reason why not."""
    if type(plant) is not Joint1DOF:
        return f"plant is a {type(plant).__name__}, not a Joint1DOF"
    pr = plant.params
    if pr.elastic:
        return "elastic joint (two masses) is not inlined"
    if plant.substeps != 1:
        return f"plant takes {plant.substeps} substeps per sample (only 1 is inlined)"
    if not plant.steps_rigid_once():
        return "plant.step_scalar is not the rigid one-substep step"
    if type(plant.environment) not in (Wall, RubberSheet, NoContact):
        return f"environment {type(plant.environment).__name__} is not inlined"
    if isinstance(servo, PSMC2):
        if type(servo).step_scalar is not PSMC2.step_scalar:
            return f"{type(servo).__name__} overrides step_scalar"
    elif isinstance(servo, SPID):
        if type(servo).step_scalar is not SPID.step_scalar:
            return f"{type(servo).__name__} overrides step_scalar"
    else:
        return f"servo {type(servo).__name__} is neither of the PSMC2 nor of the SPID family"
    if servo.dof != 1 or getattr(servo, "_scalar", None) is None:
        return "servo gains are not scalar (dof = 1, Python floats)"
    if not hasattr(servo, "_s"):
        return "servo was never reset"
    if not isinstance(admittance, Admittance) or type(admittance).step_scalar is not (
        Admittance.step_scalar
    ):
        return "admittance is not a controllers.Admittance"
    if admittance.dof != 1 or not hasattr(admittance, "_s"):
        return "admittance is not a reset one-DOF Admittance"
    if getattr(admittance, "has_position_limits", False) or getattr(
        admittance, "has_speed_limit", False
    ):
        return "admittance has limits on its state (the kernel inlines the paper's (40) only)"
    return None


def run_fused(
    servo,
    admittance,
    plant,
    f_ds: Sequence[float],
    targets: Sequence[float] | None = None,
    out: tuple[list, list, list, list, list] | None = None,
    extra: tuple[list, list, list] | None = None,
    check_every: int = 50,
    bar=None,
) -> int:
    """Run ``len(f_ds)`` samples of the closed loop; fill ``out`` and return where it ended.

    Args:
        servo, admittance, plant: a lane's objects, for which :func:`fused_reason` is None
            (not checked here), placed and reset by the caller.
        f_ds: ``f_d(k)`` [N] per sample (plain floats); its length is the sample count n.
        targets: hand target [m] per sample (plain floats), set as ``plant.hand_target``
            before each sample; None keeps the plant's ``hand_target``.
        out: lists ``(p, p_d, tau, f, sigma)`` of length >= n, written at [0, n).
        extra: lists ``(p_link, f_env, f_hand)`` (before each sample's step) or None.
        check_every: test ``plant.is_finite()`` every this many samples.
        bar: a tqdm-like object whose ``update(k)`` is called with the samples run, or None.

    Returns:
        n, or the first sample of the chunk at whose end the plant had diverged (that
        chunk's samples are written; the objects hold the state at the chunk's end).
    """
    n = len(f_ds)
    if n == 0:
        return 0
    chunk = max(1, int(check_every))
    C, S = np.zeros((1, NC)), np.zeros((1, NS))
    pack_lane(C[0], S[0], servo, admittance, plant)
    hand, hoff = plant.hand, np.zeros((1, n))
    if hand is not None and (targets is not None or plant.hand_target is not None):
        if targets is not None:  # -0.0 + t is t to the bit, for every t
            hoff[0], center = targets, -0.0
        else:  # and so is t + (-0.0)
            hoff[0], center = -0.0, plant.hand_target
        pack_hand(C[0], hand, center)
    sensor = plant.sensor
    noisy = not plant.ideal_sensor and sensor.params.noise_std > 0.0
    rng = sensor.rng
    start = rng.getstate() if noisy else None
    noise = np.array([[rng.gauss(0.0, 1.0) for _ in range(n)]]) if noisy else np.zeros((1, 1))
    delay = 0 if plant.ideal_sensor else sensor.params.delay
    db = np.zeros((1, max(1, delay)))
    db[0, :delay] = list(sensor.delay_line) if delay else []
    idx = np.zeros(1, np.int64)
    batch = Batch(C, S, np.array([f_ds], dtype=float), idx, hoff, idx, noise, idx, ["fused"],
                  np.zeros(1), db)
    record = (SIGNALS if out is not None else ()) + (EXTRA if extra is not None else ())
    sig, end = batch1dof.run_batch(batch, record, parallel=False, check_every=chunk,
                                   fill_nan=False)
    end = int(end[0])
    ran = n if end == n else min(n, end + chunk)
    for bufs, names in ((out, SIGNALS), (extra, EXTRA)):
        for buf, name in zip(bufs or (), names):
            buf[:ran] = sig[name][0, :ran].tolist()
    # write the state back (the per-call path's state after sample ran - 1)
    s = S[0].tolist()
    if isinstance(servo, SPID):
        servo.scalar_state = [s[SPD1], s[SPD2], s[SE1], s[SINT]]
    else:
        servo.scalar_state = [s[x] for x in (SA1, SA2, SA3, SPD1, SPD2, SE1, SE2)]
    servo.sigma_scalar = s[SSIG]
    admittance.scalar_state = [s[SPD], s[SVD]]
    plant.scalar_state = s[SP], s[SV]
    plant.f_env, plant.f_measured = s[SFE], s[SFM]
    if hand is not None:
        plant.f_hand = s[SFH]
    if targets is not None:
        plant.hand_target = targets[ran - 1]
    if not plant.ideal_sensor:
        sensor.filter_state = s[SY], s[SZ1], s[SZ2]
        sensor.reading = s[SFM]
        if delay:
            ring, at = db[0].tolist(), int(s[SDP])
            sensor.delay_line.clear()
            sensor.delay_line.extend(ring[at:] + ring[:at])  # oldest first
        if noisy and ran < n:  # the generator as if it had drawn only the samples run
            rng.setstate(start)
            for _ in range(ran):
                rng.gauss(0.0, 1.0)
    if bar is not None:
        bar.update(ran)
    return end
