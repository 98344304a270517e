"""The linear view: the unsaturated loop of (36) in python-control, margins and Bode plots.

While ``|τ*| < F`` (and on the sliding surface) the servo (36) is exactly the sampled PID
with acceleration feedforward (7) with backward differences::

    τ(k) = M ∇²p_d(k)/T² + K e(k) + B ∇e(k)/T + L T Σ_{i<=k} e(i),   e = p_d - p

(``tests/test_robust_linear.py`` checks this against the library's PSMC2+AFF to rounding),
so PSMC2+AFF, PSMC+AFF and SPID+AFF have the *same* linear loop. Two loops are built, in
discrete time (sample time T, the plant sampled with a zero-order hold, as the simulation
holds τ over a sample):

* **servo**: ``C(z) P(z)`` with ``C(z) = K + B(1 - z⁻¹)/T + L T/(1 - z⁻¹)`` and the
  plant ``P(s) = 1/(M_r s² + c s)`` (mass and viscous friction; Coulomb friction is not
  linear and is left out). On an arm, one loop per joint with the joint's inertia
  ``M(q0)_jj`` (armature included) and viscous friction; the smallest margin is reported.
* **contact** (1-DOF, when the scenario touches an environment or is driven by a hand):
  the loop broken at the measured force, ``A(z) T(z) K_e(z)``: the virtual object (40),
  ``A(z) = T/(1 - z⁻¹) · (T/(m + bT)) / (1 - m/(m + bT) z⁻¹)`` from -f to p_d, the
  closed servo ``T(z) = (F_f + C) P / (1 + C P)`` with ``F_f = M (1 - z⁻¹)²/T²``, and the
  environment linearised: ``K_e(z) = k + d (1 - z⁻¹)/T`` (a wall's stiffness and damping;
  the rubber's ``dφ/dx`` at the largest |f_d| and its damper; plus the hand's spring and
  damper when a hand motion is scripted), times ``z⁻ᵈ`` for a sensor delay of d samples
  (the sensor's noise and low-pass are left out).

For each loop: gain margin [dB], phase margin [deg] and their frequencies
(``control.stability_margins``), and whether the closed loop is stable (its poles inside
the unit circle).
"""

from __future__ import annotations

import math
import warnings

import numpy as np

from app.io.presets import Preset, build_environment, build_plant
from controllers import make_controller
from plants.hand import HandParams
from plants.joint1dof import Joint1DOFParams


def _tf(num, den, dt):
    import control

    return control.tf(num, den, dt)


def plant_z(mass: float, viscous: float, dt: float):
    """``1/(M_r s² + c s)`` sampled with a zero-order hold."""
    import control

    return control.sample_system(control.tf([1.0], [mass, viscous, 0.0]), dt, "zoh")


def pid_z(K: float, B: float, L: float, dt: float):
    """``K + B(1 - z⁻¹)/T + L T/(1 - z⁻¹)`` as a function of z."""
    # ((K + B/T) z - B/T)(z - 1) + L T z²  over  z (z - 1)
    num = np.polyadd(np.polymul([K + B / dt, -B / dt], [1.0, -1.0]), [L * dt, 0.0, 0.0])
    return _tf(num, [1.0, -1.0, 0.0], dt)


def aff_z(M: float, dt: float):
    """``M (1 - z⁻¹)²/T²``."""
    return _tf(np.array([1.0, -2.0, 1.0]) * M / dt ** 2, [1.0, 0.0, 0.0], dt)


def object_z(m: float, b: float, dt: float):
    """The virtual object (40) from -f to p_d."""
    g = dt / (m + b * dt)
    a = m / (m + b * dt)
    return _tf([dt * g, 0.0, 0.0], np.polymul([1.0, -1.0], [1.0, -a]), dt)


def _poly(x) -> np.ndarray:
    return np.atleast_1d(np.asarray(x[0][0], float))


def closed_servo(F, C, P):
    """``(F + C) P / (1 + C P)`` from p_d to p, formed on the polynomials (the transfer
    functions' own arithmetic would leave near-cancelling factors at z = 1)."""
    nf, df = _poly(F.num), _poly(F.den)
    nc, dc = _poly(C.num), _poly(C.den)
    n_p, dp = _poly(P.num), _poly(P.den)
    num = np.polymul(np.polyadd(np.polymul(nf, dc), np.polymul(nc, df)), n_p)
    den = np.polymul(df, np.polyadd(np.polymul(dc, dp), np.polymul(nc, n_p)))
    return _tf(num, den, P.dt)


def env_z(k: float, d: float, dt: float):
    return _tf([k + d / dt, -d / dt], [1.0, 0.0], dt)


def margins(loop) -> dict:
    """Gain margin [dB], phase margin [deg], their frequencies [rad/s], closed-loop
    stability (unity negative feedback)."""
    import control

    with warnings.catch_warnings():  # its fallback to the frequency response is expected
        warnings.simplefilter("ignore", UserWarning)
        gm, pm, _sm, wg, wp, _ws = control.stability_margins(loop)
    cl = control.feedback(loop, 1)
    poles = control.poles(cl)
    stable = bool(np.all(np.abs(poles) < 1.0 - 1e-12))
    gm_db = 20 * math.log10(gm) if gm and math.isfinite(gm) and gm > 0 else math.inf
    return {"gm_db": float(gm_db), "pm_deg": float(pm) if math.isfinite(pm) else math.inf,
            "w_gm": float(wg), "w_pm": float(wp), "stable": stable}


def _scalar(x, j: int = 0) -> float:
    return float(np.ravel(x)[j] if np.ndim(x) else x)


def contact_stiffness(preset: Preset) -> tuple[float, float] | None:
    """``(k, d)`` the sensor sees, linearised (None: no contact, no hand)."""
    k = d = 0.0
    seen = False
    sc = preset.scenario
    f_d = list(sc.f_d_switch) or [sc.f_d]
    env_kind = preset.environment.get("kind")
    if env_kind != "none" and min(f_d) < 0:
        env = build_environment(preset)
        if env_kind == "wall":
            k += env.stiffness
            d += env.damping
        else:  # rubber: the slope of φ at the largest wanted force
            x = env.indentation_for(-min(f_d))
            k += env.c3 * env.exponent * x ** (env.exponent - 1.0) + env.c1
            d += env.damping
        seen = True
    if sc.hand_motion != "none":
        h = HandParams(**preset.hand)
        k += h.stiffness
        d += h.damping
        seen = True
    return (k, d) if seen else None


def loops(preset: Preset, variant: str) -> dict:
    """The named loops (python-control transfer functions) of ``preset`` with ``variant``'s
    effective gains: ``servo`` (a list per joint on an arm) and maybe ``contact``."""
    servo = make_controller(variant, preset.gains, preset.dt, preset.dof)
    g = servo.effective_gains
    dt = preset.dt
    if preset.plant.get("kind") == "arm":
        arm = build_plant(preset)
        arm.reset()
        inertia = np.diag(arm.mass_matrix())
        out = []
        for j in range(preset.dof):
            P = plant_z(float(inertia[j]), float(arm.viscous[j]), dt)
            out.append(pid_z(_scalar(g.K, j), _scalar(g.B, j), _scalar(g.L, j), dt) * P)
        return {"servo": out}

    mass = float(preset.plant.get("mass", Joint1DOFParams.mass))
    visc = float(preset.plant.get("viscous", Joint1DOFParams.viscous))
    P = plant_z(mass, visc, dt)
    C = pid_z(_scalar(g.K), _scalar(g.B), _scalar(g.L), dt)
    out = {"servo": C * P}
    ke = contact_stiffness(preset)
    if ke is not None:
        import control

        vo = preset.virtual_object
        parts = (closed_servo(aff_z(_scalar(g.M), dt), C, P),
                 object_z(_scalar(vo.m), _scalar(vo.b), dt), env_z(ke[0], ke[1], dt))
        num, den = np.array([1.0]), np.array([1.0])
        for tf in parts:
            num, den = np.polymul(num, _poly(tf.num)), np.polymul(den, _poly(tf.den))
        delay = int(preset.sensor.get("delay", 0))
        if delay:  # the sensor's delay: z⁻ᵈ on the measured force
            den = np.polymul(den, np.r_[1.0, np.zeros(delay)])
        out["contact"] = control.tf(num, den, dt)
    return out


def linear_view(preset: Preset, variant: str) -> dict:
    """Margins of each loop; on an arm the joint with the smallest phase margin."""
    ls = loops(preset, variant)
    out = {}
    for name, loop in ls.items():
        if isinstance(loop, list):
            per = [margins(x) for x in loop]
            j = min(range(len(per)), key=lambda i: (per[i]["stable"], per[i]["pm_deg"]))
            out[name] = dict(per[j], joint=j + 1, stable=all(p["stable"] for p in per))
        else:
            out[name] = margins(loop)
    return out


def main_loop(preset: Preset, variant: str):
    """The loop drawn in the Bode plot: contact if there is one, else the servo loop
    (on an arm joint 1's)."""
    ls = loops(preset, variant)
    if "contact" in ls:
        return "contact", ls["contact"]
    s = ls["servo"]
    return ("servo (joint 1)", s[0]) if isinstance(s, list) else ("servo", s)


FLAT_KEYS = ("servo_gm_db", "servo_pm_deg", "servo_stable", "contact_gm_db", "contact_pm_deg",
             "contact_stable")


def flat(view: dict) -> dict[str, float]:
    """:func:`linear_view` as flat numbers (NaN where a loop does not exist)."""
    out = {}
    for loop in ("servo", "contact"):
        m = view.get(loop)
        out[f"{loop}_gm_db"] = m["gm_db"] if m else math.nan
        out[f"{loop}_pm_deg"] = m["pm_deg"] if m else math.nan
        out[f"{loop}_stable"] = float(m["stable"]) if m else math.nan
    return out


def effective_key(preset: Preset, variant: str) -> tuple:
    """Variants with equal effective K, B, L, M have the same linear loops."""
    g = make_controller(variant, preset.gains, preset.dt, preset.dof).effective_gains
    return tuple(tuple(np.ravel(getattr(g, k)).tolist()) for k in ("K", "B", "L", "M"))


def linear_samples(presets, variants) -> dict:
    """``{variant: {key: np.ndarray (N,)}}`` over the sample presets; computed once per
    group of variants with the same effective gains."""
    groups: dict = {}
    for v in variants:
        groups.setdefault(effective_key(presets[0], v), []).append(v)
    out = {}
    for vs in groups.values():
        rows = [flat(linear_view(p, vs[0])) for p in presets]
        arrays = {k: np.array([r[k] for r in rows], float) for k in FLAT_KEYS}
        for v in vs:
            out[v] = arrays
    return out


def bode(presets, variant: str, omega: np.ndarray) -> tuple[str, np.ndarray, np.ndarray]:
    """``(loop name, |L| (N, len(omega)), phase [deg])`` of :func:`main_loop` per preset."""
    import control

    mags, phases, name = [], [], ""
    for p in presets:
        name, loop = main_loop(p, variant)
        resp = control.frequency_response(loop, omega)
        h = np.asarray(resp.complex).ravel()
        mags.append(np.abs(h))
        phases.append(np.degrees(np.unwrap(np.angle(h))))
    return name, np.array(mags), np.array(phases)
