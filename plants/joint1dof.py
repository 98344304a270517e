"""The 1-DOF robot of Sec. III and V: the base joint seen along the end-effector's arc.

Equation of motion (5) with joint friction:

.. math:: M_r \\ddot p = \\tau - f + \\phi_{fr},\\qquad
          \\phi_{fr} \\in -F_c\\,\\mathrm{sgn}(\\dot p) - c\\,\\dot p

where ``f = f_env + f_hand`` is the force from the robot to the environment and the hand
(docs/errata.md's sign; the hand's force on the robot is ``h = -f_hand``), ``F_c`` the Coulomb
friction and ``c`` the viscous friction. All quantities are translational along the arc
of radius 0.44 m (Sec. V-A): a joint torque is ``τ·r`` and a joint angle ``p/r``.

**Friction is solved implicitly** with relation (4) of Theorem 1, per (sub)step ``h``:

.. math:: M v^+ - (M v + h u) = -h c v^+ - h F_c\\,\\mathrm{sgn}(v^+)
   \\iff v^+ = \\frac{q - h F_c\\,\\mathrm{sat}(q / (h F_c))}{M + h c},\\quad q = M v + h u

with ``u`` the sum of the other forces. So ``v^+ = 0`` exactly whenever the applied
impulse ``|q|`` is within the friction bound ``h F_c``: the mass sticks with no
chattering and slides with ``(|u| - F_c)/M`` from rest when ``|u| > F_c``. Positions are
then advanced with the new velocity (semi-implicit Euler, symplectic for the contact
springs).

**Optional elastic joint** (``elastic=True``): the harmonic drive of Sec. V-A as a motor
mass ``M_m`` and a link mass ``M_l = M_r - M_m`` joined by a spring ``k_j`` and damper
``d_j``. The encoder is on the motor (Sec. V-A), so :meth:`Joint1DOF.position` reports the
motor side; friction acts on the motor side (the gear's wave generator and the motor
bearings); the environment, the hand and the force sensor are on the link.

Internal substeps: ``substeps = 0`` picks ``n`` so that ``ω h <= 0.2`` for the stiffest
mode (environment, hand, joint spring) and ``h d / M <= 0.5`` for the dampers. With the
defaults (pole 2e5 N/m, 10 kg) one substep suffices.
"""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

import numpy as np

from controllers.errors import PsmcError

from .contact import NoContact, RubberSheet, Wall
from .coulomb import coulomb_velocity
from .hand import SpringHand1D
from .sensor import ForceSensor
from .validate import check_fields, check_number, nonnegative, positive


class PlantError(PsmcError, ValueError):
    """A plant parameter is out of its allowed range."""


def _check(name: str, value, low: float = 0.0, strict: bool = False) -> float:
    return check_number(name, value, low, strict, PlantError)


@dataclasses.dataclass(frozen=True)
class Joint1DOFParams:
    """Parameters of the base joint along the arc (translational units at r = 0.44 m).

    Defaults and why:

    - ``mass = 10 kg``: the HP3J base joint's inertia about its axis seen at 0.44 m. The
      motor's rotor (a ~400 W AC servo, ~1e-4 kg·m²) through the gear ratio 100 reflects
      1e-4·100² = 1 kg·m², i.e. 1/0.44² ≈ 5 kg at the arc; the arm itself (links, motors
      of joints 2-6, the sensor) adds another ~1 kg·m², ~5 kg. AFF's M = 10 kg of Sec. V-A
      is then close to M_r, as the theory of Sec. III-B asks. This is the least certain
      default (the paper says M_r was hard to estimate; a smaller rotor, ~0.3e-4 kg·m²,
      would give M_r ≈ 6 kg) and the one the closed-loop results depend on most: with
      ``mass = 6`` more of Sec. V's claims reproduce (see tests/test_experiments.py).
      It was fixed at 10 kg before any claim was checked and is not tuned to them.
    - ``coulomb = 10 N``: measured in Fig. 4(a) (4.4 N·m at the joint).
    - ``viscous = 5 N·s/m``: Fig. 4(a) is nearly flat in velocity; 5 N·s/m adds 0.5 N at
      0.1 m/s (≈ 1 N·m·s/rad at the joint).
    - elastic joint (off by default): ``motor_mass = 6 kg`` of the 10 (the reflected rotor
      plus gear input), ``joint_stiffness = 7e4 N/m`` (a size-20 harmonic drive's
      ~1.3e4 N·m/rad low-torque stiffness, /0.44²), ``joint_damping = 40 N·s/m``
      (ζ ≈ 0.05 for the 21 Hz link mode).
    - ``radius = 0.44 m`` and ``gear_ratio = 100`` (Sec. V-A): used for conversions only.

    Attributes:
        mass: M_r in [kg] (the total, motor + link when elastic), > 0.
        coulomb: Coulomb friction F_c in [N], >= 0.
        viscous: viscous friction c in [N·s/m], >= 0.
        elastic: model the harmonic drive as two masses and a spring.
        motor_mass: M_m in [kg], in (0, mass) (elastic only).
        joint_stiffness: k_j in [N/m], > 0 (elastic only).
        joint_damping: d_j in [N·s/m], >= 0 (elastic only).
        radius: arc radius in [m], > 0.
        gear_ratio: motor turns per joint turn, > 0.
        substeps: integration substeps per sample; 0 = automatic.
        position_limit: |p| in [m] beyond which the state counts as diverged.
        speed_limit: |v| in [m/s] beyond which the state counts as diverged.
    """

    mass: float = positive(10.0)
    coulomb: float = nonnegative(10.0)
    viscous: float = nonnegative(5.0)
    elastic: bool = False
    motor_mass: float = 6.0  # > 0, and < mass when elastic: checked below
    joint_stiffness: float = positive(7.0e4)
    joint_damping: float = nonnegative(40.0)
    radius: float = positive(0.44)
    gear_ratio: float = positive(100.0)
    substeps: int = 0
    position_limit: float = positive(10.0)
    speed_limit: float = positive(100.0)

    def __post_init__(self) -> None:
        check_fields(self, PlantError)
        if not isinstance(self.elastic, (bool, np.bool_)):
            raise PlantError(f"elastic must be true or false, got {self.elastic!r}")
        object.__setattr__(self, "elastic", bool(self.elastic))
        mm = _check("motor_mass", self.motor_mass, strict=True)
        if self.elastic and mm >= self.mass:
            raise PlantError(
                f"motor_mass = {mm:g} is out of range; allowed (0, mass = {self.mass:g})"
            )
        object.__setattr__(self, "motor_mass", mm)
        if (
            isinstance(self.substeps, bool)
            or int(self.substeps) != self.substeps
            or not (0 <= self.substeps <= 1000)
        ):
            raise PlantError(f"substeps = {self.substeps!r} is out of range; allowed 0..1000")
        object.__setattr__(self, "substeps", int(self.substeps))

    @property
    def link_mass(self) -> float:
        """M_l = M_r - M_m in [kg] (elastic only)."""
        return self.mass - self.motor_mass

    @property
    def joint_friction_torque(self) -> float:
        """Coulomb friction at the joint in [N·m] (``coulomb · radius``)."""
        return self.coulomb * self.radius


class Joint1DOFState(NamedTuple):
    """Everything the plant knows at the current sample (SI units)."""

    p: float  #: servo position [m] (motor side when elastic)
    v: float  #: servo velocity [m/s]
    p_link: float  #: link (end-effector) position [m]
    v_link: float  #: link velocity [m/s]
    f_env: float  #: robot -> environment [N] (<= 0)
    f_hand: float  #: robot -> hand [N] (= -h)
    f_true: float  #: f_env + f_hand [N]
    f_measured: float  #: sensor reading [N]
    stuck: bool  #: friction holds the (motor) mass exactly still


class Joint1DOF:
    """The 1-DOF robot: ``reset``, ``position``, ``measured_force``, ``step``.

    Args:
        params: :class:`Joint1DOFParams` (defaults documented there).
        environment: :class:`~plants.contact.NoContact` (default), ``Wall`` or ``RubberSheet``.
        sensor: a :class:`~plants.sensor.ForceSensor` (default: ideal).
        hand: a :class:`~plants.hand.SpringHand1D` or None; active while
            :attr:`hand_target` is a float.
        dt: sample time T in [s].
    """

    dof = 1

    def __init__(
        self,
        params: Joint1DOFParams | None = None,
        environment=None,
        sensor=None,
        hand: SpringHand1D | None = None,
        dt: float = 1e-3,
    ) -> None:
        self.params = params if params is not None else Joint1DOFParams()
        if not isinstance(self.params, Joint1DOFParams):
            raise PlantError(f"params must be a Joint1DOFParams, got {type(self.params).__name__}")
        self.dt = _check("dt", dt, strict=True)
        self.environment = environment if environment is not None else NoContact()
        if not callable(getattr(self.environment, "force", None)):
            raise PlantError("environment must have a force(p, v) method (see plants.contact)")
        self.sensor = sensor if sensor is not None else ForceSensor(dt=self.dt)
        if abs(self.sensor.dt - self.dt) > 1e-15:
            raise PlantError(f"sensor dt = {self.sensor.dt:g} differs from plant dt = {self.dt:g}")
        self.hand = hand
        self._elastic = self.params.elastic
        self.hand_target: float | None = None
        pr = self.params
        self.substeps = pr.substeps or self._auto_substeps()
        self._h = self.dt / self.substeps
        self._hFc = self._h * pr.coulomb
        self._env = None if isinstance(self.environment, NoContact) else self.environment.force
        self._ideal = self.sensor.is_ideal
        if pr.elastic:
            m_servo, self._Ml = pr.motor_mass, pr.link_mass
            step = self._step_elastic
        else:
            m_servo = self._Ml = pr.mass
            step = self._step_rigid
            if self.substeps == 1 and hand is None:
                step = self._specialised_step(step)
        self.step_scalar = step  # type: ignore[method-assign]
        # Constants of the inner loop, unpacked in one go on the fast path.
        self._c = (
            m_servo,
            self._h,
            self._hFc,
            m_servo + self._h * pr.viscous,
            self._env,
            self._ideal,
        )
        self.reset()

    def _specialised_step(self, generic):
        """The bench's path: rigid, one substep, no hand; the contact law inlined."""
        pr, env = self.params, self.environment
        base = (pr.mass, self._h, self._hFc, pr.mass + self._h * pr.viscous)
        if type(env) is Wall:
            self._cw = base + (env.stiffness, env.damping, env.surface, 0.0, 1.0, self._ideal)
        elif type(env) is RubberSheet:
            self._cw = base + (env.c1, env.damping, env.surface, env.c3, env.exponent, self._ideal)
        elif type(env) is NoContact:
            self._cw = base + (0.0, 0.0, -math.inf, 0.0, 1.0, self._ideal)
        else:
            return generic
        return self._step_inline

    def _step_inline(self, tau: float) -> None:
        """:meth:`_step_rigid` (one substep, no hand) with the Coulomb step of
        :func:`coulomb_velocity` and ``f_env = -max(0, k x + c3 x^n - d v)`` for ``x > 0``
        inlined, as the bench's per-call path (Wall: c3 = 0; RubberSheet: k = c1; NoContact:
        surface = -inf)."""
        M, h, hb, den, k, d, surface, c3, n, ideal = self._cw
        q = M * self._v + h * (tau - self.f_env)
        if q > hb:
            v = (q - hb) / den
        elif q < -hb:
            v = (q + hb) / den
        else:
            v = 0.0
        p = self._p + h * v
        self._p = p
        self._v = v
        x = surface - p
        if x > 0.0:
            push = (c3 * x**n + k * x if c3 else k * x) - d * v
            fe = -push if push > 0.0 else 0.0
        else:
            fe = 0.0
        self.f_env = fe
        self.f_measured = fe if ideal else self.sensor.measure_scalar(fe)

    def _auto_substeps(self) -> float:
        pr = self.params
        env = self.environment
        k = env.stiffness_bound() if hasattr(env, "stiffness_bound") else 0.0
        d = env.damping_bound() if hasattr(env, "damping_bound") else 0.0
        if self.hand is not None:
            k += self.hand.params.stiffness
            d += self.hand.params.damping
        m_out = pr.link_mass if pr.elastic else pr.mass
        w2 = k / m_out
        rate = d / m_out
        if pr.elastic:
            inv = 1.0 / pr.motor_mass + 1.0 / pr.link_mass
            w2 += pr.joint_stiffness * inv
            rate += pr.joint_damping * inv
        n_w = math.ceil(self.dt * math.sqrt(w2) / 0.2)
        n_d = math.ceil(self.dt * rate / 0.5)
        return max(1, n_w, n_d)

    def set_coulomb(self, coulomb: float) -> None:
        """Change the Coulomb bound F_c [N] from the next step (``params`` keeps the
        original): lets a caller drive a velocity-dependent law such as Stribeck's
        (:mod:`app.logs.record`). Every step path reads the bound from ``_c`` / ``_cw``."""
        fc = _check("coulomb", coulomb)
        self._hFc = self._h * fc
        self._c = self._c[:2] + (self._hFc,) + self._c[3:]
        if hasattr(self, "_cw"):
            self._cw = self._cw[:2] + (self._hFc,) + self._cw[3:]

    # -- state ---------------------------------------------------------------------------
    def reset(self, p0: float = 0.0, v0: float = 0.0) -> None:
        """Place the robot (motor and link together, spring relaxed) at ``p0`` [m], ``v0`` [m/s].

        The sensor's filter starts in steady state at the force of that state.
        """
        p0 = float(np.asarray(p0, dtype=float).reshape(-1)[0])
        v0 = float(np.asarray(v0, dtype=float).reshape(-1)[0])
        if not (math.isfinite(p0) and math.isfinite(v0)):
            raise PlantError(f"p0 and v0 must be finite, got {p0!r}, {v0!r}")
        self._p = self._pl = p0
        self._v = self._vl = v0
        self._update_forces()
        self.f_measured = float(self.sensor.reset(self.f_true))

    def _update_forces(self) -> None:
        pl, vl = self.link_position, self.link_velocity
        self.f_env = self._env(pl, vl) if self._env is not None else 0.0
        if self.hand is not None and self.hand_target is not None:
            self.f_hand = -self.hand.force_on_robot(self.hand_target, pl, vl)
        else:
            self.f_hand = 0.0

    def position(self) -> np.ndarray:
        """``p(k)`` (1,) [m]: what the servo's encoder reads (motor side when elastic)."""
        return np.array([self._p])

    def measured_force(self) -> np.ndarray:
        """``f(k)`` (1,) [N]: the force sensor's reading (robot -> environment and hand)."""
        return np.array([self.f_measured])

    def position_scalar(self) -> float:
        """:meth:`position` as a plain float."""
        return self._p

    def measured_force_scalar(self) -> float:
        """:meth:`measured_force` as a plain float."""
        return self.f_measured

    def velocity_scalar(self) -> float:
        """Servo-side velocity [m/s]."""
        return self._v

    @property
    def link_position(self) -> float:
        """End-effector position [m] (equals the servo position when rigid)."""
        return self._pl if self._elastic else self._p

    @property
    def link_velocity(self) -> float:
        """End-effector velocity [m/s]."""
        return self._vl if self._elastic else self._v

    @property
    def f_true(self) -> float:
        """``f_env + f_hand`` [N]: the force the sensor would read if it were ideal."""
        return self.f_env + self.f_hand

    @property
    def stuck(self) -> bool:
        """True while friction holds the (motor) mass exactly still."""
        return self._v == 0.0

    def state(self) -> Joint1DOFState:
        """The current state and forces as a :class:`Joint1DOFState`."""
        return Joint1DOFState(
            self._p,
            self._v,
            self.link_position,
            self.link_velocity,
            self.f_env,
            self.f_hand,
            self.f_true,
            self.f_measured,
            self.stuck,
        )

    # -- the scalar step's numbers, for the runners that inline it (app.run.fast1dof, batch1dof)
    @property
    def scalar_coefficients(self) -> tuple:
        """The step's coefficients ``(M, h, h b, den, ...)`` (read only)."""
        return self._c

    @property
    def ideal_sensor(self) -> bool:
        """True when the sensor reading is the true force (its model is skipped)."""
        return self._ideal

    @property
    def scalar_state(self) -> tuple[float, float]:
        """``(p, v)`` of the rigid joint, as floats."""
        return self._p, self._v

    @scalar_state.setter
    def scalar_state(self, value) -> None:
        self._p, self._v = value

    def steps_rigid_once(self) -> bool:
        """True when :meth:`step_scalar` is the rigid one-substep step (the one inlined)."""
        step = getattr(self.step_scalar, "__func__", None)
        return self.substeps == 1 and step in (Joint1DOF._step_inline, Joint1DOF._step_rigid)

    def is_finite(self) -> bool:
        """False once the state is non-finite or beyond the position/speed limits."""
        pr = self.params
        return (
            math.isfinite(self._p)
            and math.isfinite(self._v)
            and math.isfinite(self.link_position)
            and abs(self.link_position) < pr.position_limit
            and abs(self.link_velocity) < pr.speed_limit
            and abs(self._p) < pr.position_limit
            and abs(self._v) < pr.speed_limit
        )

    # -- dynamics ------------------------------------------------------------------------
    def step(self, tau) -> None:
        """Apply ``τ(k)`` [N] (array of shape (1,) or a float) over ``[k, k+1)``."""
        self.step_scalar(float(np.asarray(tau, dtype=float).reshape(-1)[0]))

    def step_scalar(self, tau: float) -> None:  # replaced per instance in __init__
        """Apply ``τ(k)`` [N] (plain float) over one sample."""
        raise NotImplementedError

    def _hand_force(self, p: float, v: float) -> float:
        hp = self.hand.params  # type: ignore[union-attr]
        h = hp.stiffness * (self.hand_target - p) - hp.damping * v  # type: ignore[operator]
        cap = hp.max_force
        return cap if h > cap else (-cap if h < -cap else h)

    def _step_rigid(self, tau: float) -> None:
        """Rigid joint with substeps: M_r v̇ = τ - f_env + h + friction (relation (4))."""
        M, h, hb, den, env, ideal = self._c
        p, v = self._p, self._v
        hand = self.hand_target is not None and self.hand is not None
        fe = self.f_env
        for i in range(self.substeps):
            if i and env is not None:
                fe = env(p, v)
            u = tau - fe
            if hand:
                u += self._hand_force(p, v)
            v = coulomb_velocity(M, v, h, u, hb, den)
            p += h * v
        self._p = p
        self._v = v
        self._measure(p, v, env, hand, ideal)

    def _step_elastic(self, tau: float) -> None:
        """Two masses and the harmonic drive's spring; friction (implicit) on the motor."""
        Mm, h, hb, den, env, ideal = self._c
        pr = self.params
        pm, vm, pl, vl = self._p, self._v, self._pl, self._vl
        Ml, kj, dj = self._Ml, pr.joint_stiffness, pr.joint_damping
        hand = self.hand_target is not None and self.hand is not None
        fe = self.f_env
        for i in range(self.substeps):
            if i and env is not None:
                fe = env(pl, vl)
            s = kj * (pm - pl) + dj * (vm - vl)  # spring+damper force from motor on link
            vm = coulomb_velocity(Mm, vm, h, tau - s, hb, den)
            u = s - fe
            if hand:
                u += self._hand_force(pl, vl)
            vl += h * u / Ml
            pm += h * vm
            pl += h * vl
        self._p, self._v, self._pl, self._vl = pm, vm, pl, vl
        self._measure(pl, vl, env, hand, ideal)

    def _measure(self, pl: float, vl: float, env, hand: bool, ideal: bool) -> None:
        fe = env(pl, vl) if env is not None else 0.0
        fh = -self._hand_force(pl, vl) if hand else 0.0
        f = fe + fh if hand else fe
        self.f_env, self.f_hand = fe, fh
        self.f_measured = f if ideal else self.sensor.measure_scalar(f)


__all__ = ["Joint1DOF", "Joint1DOFParams", "Joint1DOFState", "PlantError"]
