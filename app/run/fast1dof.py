"""The fused 1-DOF closed loop: one Python loop over samples, every law inlined.

:func:`app.experiments.common.run_1dof` steps a lane with five calls per sample
(``plant.position_scalar``, ``plant.measured_force_scalar``, ``admittance.step_scalar``,
``servo.step_scalar``, ``plant.step_scalar``); the calls, not the arithmetic, are most of
the cost. :func:`run_fused` does the same sample with no call at all (one, to the sensor,
when it is not ideal):

1. ``p(k)`` and ``f(k)`` are the plant's state after the previous sample;
2. the virtual object (40): ``v_d = c_a v_d - c_b (f - f_d)``, ``p_d += T v_d``;
3. the servo: (36a)-(36e) with the coefficients (31)-(34) for the PSMC2 family, or the
   saturated PID (7) for SPID, in exactly the arithmetic of their ``step_scalar``;
4. the rigid joint (5) over one sample with friction solved implicitly by relation (4)
   (``v⁺ = (q ∓ h F_c)/(M + h c)`` or 0), then the environment's force at the new state
   (Wall, RubberSheet or NoContact, inlined as in ``Joint1DOF._step_inline``), the
   hand's capped spring-damper force (``Joint1DOF._hand_force``) and the sensor reading.

**One source of parameters.** Nothing is recomputed here: the servo's coefficients are
its ``_scalar`` tuple (built by ``_update_coefficients`` from its ``effective_gains``), the
admittance's are its ``_scalar`` ``(m/(m+bT), T/(m+bT))``, the plant's its ``_c`` tuple
``(M, h, h F_c, M + h c, ...)``, the environment's and the hand's their frozen params.
The same floating-point operations run in the same order, so the traces equal the
per-call path's to the last bit (``tests/test_fast1dof.py``).

**State.** The servo (``_s``, ``sigma_scalar``), the admittance (``_s``) and the plant
(``_p``, ``_v``, ``f_env``, ``f_hand``, ``f_measured``, ``hand_target``) are written back
at the end of every chunk of ``check_every`` samples, so after a run they hold exactly
what the per-call path leaves, and a run can be continued by either path. (Like
``step_scalar`` itself, the kernel does not touch the servo's and the admittance's
*array* state, ``servo.a1`` ... / ``admittance.p_d``; ``Lane.reset`` re-synchronises
both.) The sensor keeps its own state (its ``measure_scalar`` is called).

**Where it applies** (:func:`fused_reason` says why not otherwise; the caller then uses
the per-call path): a :class:`~plants.joint1dof.Joint1DOF` with a rigid joint and one
substep per sample, an environment of exactly the types ``Wall``, ``RubberSheet`` or
``NoContact``, any sensor and hand; a servo of the PSMC2 or SPID family whose
``step_scalar`` is the library's, with scalar gains and ``dof = 1``; an
:class:`~controllers.Admittance` with ``dof = 1``.

One documented corner: for a ``RubberSheet`` with ``c3 = 0`` and a hand, the plant
evaluates ``0·x^n + c1 x`` and the kernel ``c1 x`` (the hand-less plant does the same as
the kernel); the two differ only if ``x^n`` overflows, i.e. never before divergence.
"""

from __future__ import annotations

import math
from typing import Sequence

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
        bar: a tqdm-like object whose ``update(k)`` is called per chunk, or None.

    Returns:
        n, or the first sample of the chunk at whose end the plant had diverged (that
        chunk's samples are written; the objects hold the state at the chunk's end).
    """
    n = len(f_ds)
    P, PD, TAU, FF, SIG = out if out is not None else ([0.0] * n for _ in range(5))
    rec_extra = extra is not None
    PL, FE, FH = extra if rec_extra else (None, None, None)

    # -- coefficients, from the objects themselves --------------------------------------
    spid = isinstance(servo, SPID)
    if spid:
        M_T2, B_T, Kp, Li, F = servo.scalar_coefficients
        Cs = C1 = C2 = C3 = D = H_T = J_T2 = E1 = Bd = 0.0
        T_s = servo.dt
        pd1, pd2, e1, integral = servo.scalar_state
        a1 = a2 = a3 = e2 = 0.0
    else:
        Cs, C1, C2, C3, D, M_T2, H_T, J_T2, E1, Bd, F = servo.scalar_coefficients
        B_T = Kp = Li = 0.0
        T_s = servo.T2  # T² of (36e)
        a1, a2, a3, pd1, pd2, e1, e2 = servo.scalar_state
        integral = 0.0
    mF = -F
    sigma = getattr(servo, "sigma_scalar", 0.0)
    ca, cb = admittance.scalar_coefficients
    T_a = admittance.dt
    p_d, v_d = admittance.scalar_state

    M, h, hb, den = plant.scalar_coefficients[:4]
    env = plant.environment
    if type(env) is Wall:
        ks, ds, surface, c3, ex = env.stiffness, env.damping, env.surface, 0.0, 1.0
    elif type(env) is RubberSheet:
        ks, ds, surface, c3, ex = env.c1, env.damping, env.surface, env.c3, env.exponent
    else:
        ks, ds, surface, c3, ex = 0.0, 0.0, -math.inf, 0.0, 1.0
    sensor = plant.sensor
    ideal = plant.ideal_sensor
    measure = sensor.measure_scalar
    hand_obj = plant.hand
    target = plant.hand_target
    has_targets = targets is not None
    hand = hand_obj is not None and (has_targets or target is not None)
    if hand_obj is not None:
        hp = hand_obj.params
        Kh, Dh, cap = hp.stiffness, hp.damping, hp.max_force
    else:
        Kh = Dh = cap = 0.0
    mcap = -cap
    # f_hand when the hand is off: the plant writes 0.0 if it has a hand, else leaves it.
    fh_off = 0.0 if hand_obj is not None else plant.f_hand

    p, v = plant.scalar_state
    fe, fh, fm = plant.f_env, plant.f_hand, plant.f_measured

    chunk = max(1, int(check_every))
    for k0 in range(0, n, chunk):
        k1 = min(n, k0 + chunk)
        for k in range(k0, k1):
            if has_targets:
                target = targets[k]
            if rec_extra:
                PL[k] = p
                FE[k] = fe
                FH[k] = fh
            # (40): the virtual object, with f(k) = fm, p(k) = p
            v_d = ca * v_d - cb * (fm - f_ds[k])
            p_d += T_a * v_d
            e = p_d - p
            if spid:  # (7), clipped
                integral += T_s * e
                tau_star = M_T2 * (p_d - 2.0 * pd1 + pd2) + B_T * (e - e1) + Kp * e + Li * integral
                tau = F if tau_star > F else (mF if tau_star < mF else tau_star)
                pd2 = pd1
                pd1 = p_d
                e1 = e
                sigma = e
            else:  # (36a)-(36e)
                tau_f = M_T2 * (p_d - 2.0 * pd1 + pd2)
                sigma = e + H_T * (e - e1) + J_T2 * (e - 2.0 * e1 + e2)
                tau_star = tau_f + Cs * sigma + C1 * a1 - C2 * a2 + C3 * a3
                tau = F if tau_star > F else (mF if tau_star < mF else tau_star)
                a = (E1 * a1 - Bd * a2 + T_s * (tau - tau_f)) / D
                a3 = a2
                a2 = a1
                a1 = a
                pd2 = pd1
                pd1 = p_d
                e2 = e1
                e1 = e
            P[k] = p
            PD[k] = p_d
            TAU[k] = tau
            FF[k] = fm
            SIG[k] = sigma
            # (5) over one sample, friction by relation (4)
            u = tau - fe
            if hand:
                hf = Kh * (target - p) - Dh * v
                u += cap if hf > cap else (mcap if hf < mcap else hf)
            q = M * v + h * u
            if q > hb:
                v = (q - hb) / den
            elif q < -hb:
                v = (q + hb) / den
            else:
                v = 0.0
            p = p + h * v
            x = surface - p
            if x > 0.0:
                push = (c3 * x**ex + ks * x if c3 else ks * x) - ds * v
                fe = -push if push > 0.0 else 0.0
            else:
                fe = 0.0
            if hand:
                hf = Kh * (target - p) - Dh * v
                fh = -(cap if hf > cap else (mcap if hf < mcap else hf))
                f = fe + fh
            else:
                fh = fh_off
                f = fe
            fm = f if ideal else measure(f)
        # write the state back (the per-call path's state after sample k1 - 1)
        if spid:
            servo.scalar_state = [pd1, pd2, e1, integral]
        else:
            servo.scalar_state = [a1, a2, a3, pd1, pd2, e1, e2]
        servo.sigma_scalar = sigma
        admittance.scalar_state = [p_d, v_d]
        plant.scalar_state = p, v
        plant.f_env, plant.f_hand, plant.f_measured = fe, fh, fm
        if has_targets:
            plant.hand_target = target
        if bar is not None:
            bar.update(k1 - k0)
        if not plant.is_finite():
            return k0
    return n
