"""The joint-space control of one arm lane: admittance (40) + servo (36)/(7) for all joints,
as one compiled call or its numpy twin (moved from :mod:`app.run.arm_lanes`, whose lanes
step it; the task-space lanes use it too)."""

from __future__ import annotations

import numpy as np

from app.run import joint_servo_kernel as _kernel
from app.run.kernel_buffers import (
    CP_C_A,
    CP_C_B,
    CP_F,
    CP_F_SAT,
    CP_GAMMA,
    CP_NEG_F,
    CP_P_MAX,
    CP_P_MIN,
    CP_T,
    CP_V_MAX,
    CS_V_D,
    G_A,
    G_E,
    G_PD,
    N_HIST,
    N_LAGS,
    O_A,
    O_SIGMA,
    O_TAU_STAR,
)
from controllers import SPID, psmc2_coefficients

_WARMED = False


def _warm_up() -> None:
    """Compile (or load from numba's on-disk cache) the lane kernels once per process."""
    global _WARMED
    if not _WARMED:
        _kernel.warm_up()
        _WARMED = True


class JointControl:
    """Admittance (40) + servo (36)/(7) for all joints of one lane: one compiled call
    (:func:`app.run.joint_servo_kernel.control_into`, backend ``"numba"``) or a dozen numpy calls
    (:meth:`step_numpy`, backend ``"numpy"``).

    The same laws as :class:`controllers.Admittance` and the lead's servos (same state,
    same coefficients (31)-(34), rounding differs at the 1e-12 level), arranged for speed:
    the state is one array ``H[group, lag, joint]`` with groups ``a`` (the proxy state of
    (36e), or SPID's integral), ``p_d`` and ``e = p_d − p`` at lags 0-3, so that
    ``τ*``, ``σ`` and the new ``a`` are one multiply-and-sum with a coefficient tensor and
    the history shift is one slice copy. ``H`` and ``v_d`` are views of ``CS`` (13, dof), and the
    coefficients are also laid out in ``CP`` (46, dof), the arrays the numba kernels read
    (rows named in :mod:`app.run.kernel_buffers`); ``CP``, ``CS`` and the desired force
    row ``fd`` are views of one array ``C``, the control buffer of
    :func:`app.run.joint_servo_kernel.lane_sample`.

    The servo and the admittance stay the source of truth for gains and parameters: a new
    ``servo.gains`` or ``admittance.set_params`` is picked up at the next step (identity
    check), and after each step ``servo.a1 ... e2`` / ``admittance.p_d, v_d`` are views of
    this state. If someone steps or resets them directly, the kernel reloads from them.

    What the lanes (:mod:`app.run.arm_lanes`, :mod:`app.run.task_space`,
    :mod:`app.run.task_jt`) read besides ``C``, ``CP``, ``CS``, ``fd`` and ``H``:
    ``synced_gains`` (the ``effective_gains`` the coefficients were built from), ``stale()``
    (the servo's or admittance's state arrays were replaced), ``bound_views`` and
    ``adm_params`` (what :meth:`sync` bound), ``results`` (the last step's rows: p_d 1,
    σ 5, τ* 6; a lane sets it to its output block), and the (36d) coefficients
    ``hist_coef``, ``hist``, ``gamma``, ``tau_max``, ``tau_min``, ``tau_sat``.
    """

    def __init__(self, servo, admittance, backend: str | None = None) -> None:
        self.servo, self.adm = servo, admittance
        if backend is None:
            backend = "numba" if _kernel.AVAILABLE else "numpy"
        # "numba": app.run.joint_servo_kernel.control_into; "numpy": step_numpy
        self.backend = backend
        if backend == "numba":
            _warm_up()
        self.spid = isinstance(servo, SPID)
        self.dt = float(servo.dt)
        self.dof = int(servo.dof)
        self.synced_gains = None
        self.adm_params = (None, None, None)
        # numba layout (app.run.joint_servo_kernel.control_into): coefficients CP, state CS and the
        # desired force fd, views of one array C (what app.run.joint_servo_kernel.lane_sample reads)
        self.C = np.zeros((_kernel.N_C, self.dof))
        self.CP = self.C[: _kernel.N_CP]
        self.CP[CP_T] = self.dt
        self.CS = self.C[_kernel.N_CP : _kernel.N_CP + _kernel.N_CS]
        self.fd = self.C[_kernel.N_CP + _kernel.N_CS]
        # the lanes' output block (app.run.joint_servo_kernel.lane_sample)
        self.out_shape = (8, self.dof)
        self.H = self.CS[:N_HIST].reshape(3, N_LAGS, self.dof)  # views of CS
        self.hist = self.CS[:N_HIST]
        self.vd = self.CS[CS_V_D]
        self.bound_views = None
        self.results = (None,) * 7  # the last step's rows: p_d 1, sigma 5, tau_star 6
        self.load()

    def _set_result(self, row: int, value) -> None:
        res = list(self.results)
        res[row] = value
        self.results = tuple(res)

    p_d = property(lambda self: self.results[1], lambda self, v: self._set_result(1, v),
                   doc="p_d(k) of the last step, (dof,).")
    sigma = property(lambda self: self.results[5], lambda self, v: self._set_result(5, v),
                     doc="σ(k) of the last step, (dof,).")
    tau_star = property(lambda self: self.results[6], lambda self, v: self._set_result(6, v),
                        doc="τ*(k) of the last step, (dof,).")

    # -- coefficients ------------------------------------------------------------------
    def _coefficients(self) -> None:
        g = self.servo.effective_gains
        T, d = self.dt, self.dof
        K, B, L, M, H, J, F = (np.broadcast_to(np.asarray(getattr(g, n), float), (d,))
                               for n in ("K", "B", "L", "M", "H", "J", "F"))
        C = np.zeros((3, 3, N_LAGS, d))  # [output: tau*, sigma, a_new][group][lag]
        M_T2 = M / T**2
        tau_f = np.zeros((3, N_LAGS, d))
        tau_f[G_PD, 0], tau_f[G_PD, 1], tau_f[G_PD, 2] = M_T2, -2 * M_T2, M_T2  # (36a)
        if self.spid:
            B_T = B / T
            C[O_TAU_STAR] = tau_f
            C[O_TAU_STAR, G_E, 0] += B_T + K + L * T
            C[O_TAU_STAR, G_E, 1] -= B_T
            C[O_TAU_STAR, G_A, 1] += L
            C[O_SIGMA, G_E, 0] = 1.0
            C[O_A, G_A, 1], C[O_A, G_E, 0] = 1.0, T  # I(k) = I(k-1) + T e(k)
            gamma = np.zeros(d)
        else:
            Cs, C1, C2, C3, D = psmc2_coefficients(K, B, L, H, J, T)
            s0, s1, s2 = 1 + H / T + J / T**2, -(H / T + 2 * J / T**2), J / T**2
            C[O_SIGMA, G_E, 0], C[O_SIGMA, G_E, 1], C[O_SIGMA, G_E, 2] = s0, s1, s2  # (36b)
            C[O_TAU_STAR] = tau_f + Cs * C[O_SIGMA]  # (36c)
            C[O_TAU_STAR, G_A, 1], C[O_TAU_STAR, G_A, 2], C[O_TAU_STAR, G_A, 3] = C1, -C2, C3
            gamma = T * T / D  # (36e)
            C[O_A] = -gamma * tau_f
            C[O_A, G_A, 1], C[O_A, G_A, 2] = (2 * B + K * T) / D, -B / D
        self.hist_coef = C.reshape(3, N_HIST, d).copy()
        self.gamma = gamma
        self.tau_max, self.tau_min = F.copy(), -F
        self.tau_sat = F * (1 - 1e-12)
        CP = self.CP
        CP[:CP_GAMMA] = self.hist_coef.reshape(CP_GAMMA, d)
        CP[CP_GAMMA], CP[CP_F], CP[CP_NEG_F] = gamma, self.tau_max, self.tau_min
        CP[CP_F_SAT] = self.tau_sat
        self.synced_gains = g

    def _admittance_coefficients(self) -> None:
        adm = self.adm
        m = np.broadcast_to(np.asarray(adm.m, float), (self.dof,))
        b = np.broadcast_to(np.asarray(adm.b, float), (self.dof,))
        den = m + b * self.dt
        self._ca, self._cb = m / den, self.dt / den
        self.CP[CP_C_A], self.CP[CP_C_B] = self._ca, self._cb
        self._lo, self._hi, self._vmax = adm.limits  # the virtual object's own limits
        self._limited = adm.has_position_limits or adm.has_speed_limit
        self.CP[CP_P_MIN], self.CP[CP_P_MAX], self.CP[CP_V_MAX] = adm.limits
        self.adm_params = (adm.m, adm.b, adm.limits)

    # -- state -------------------------------------------------------------------------
    def load(self) -> None:
        """Copy the servo's and the admittance's state in (after their reset or step)."""
        s, adm, H = self.servo, self.adm, self.H
        H[:] = 0.0
        if self.spid:
            H[G_A, 0] = s.integral
            H[G_E, 0] = s.e1
        else:
            H[G_A, 0], H[G_A, 1], H[G_A, 2] = s.a1, s.a2, s.a3
            H[G_E, 0], H[G_E, 1] = s.e1, s.e2
        H[G_PD, 0], H[G_PD, 1] = s.pd1, s.pd2
        self.vd[:] = adm.v_d
        self._export()

    def _export(self) -> None:
        """Point the servo's and admittance's state at this kernel's arrays (views).

        Between steps lag 0 holds sample k, i.e. the servo's ``a1, pd1, e1`` ("k-1" for
        the next step); the next step shifts the lags before it writes lag 0.
        """
        s, adm, H = self.servo, self.adm, self.H
        if self.spid:
            s.integral, s.e1 = H[G_A, 0], H[G_E, 0]
        else:
            s.a1, s.a2, s.a3 = H[G_A, 0], H[G_A, 1], H[G_A, 2]
            s.e1, s.e2 = H[G_E, 0], H[G_E, 1]
        s.pd1, s.pd2 = H[G_PD, 0], H[G_PD, 1]
        adm.p_d, adm.v_d = H[G_PD, 0], self.vd
        self.bound_views = (s.pd1, adm.v_d)

    def _adm_changed(self) -> bool:
        """New ``m``, ``b`` or limits on the admittance since the coefficients were built."""
        adm, key = self.adm, self.adm_params
        return key[0] is not adm.m or key[1] is not adm.b or key[2] is not adm.limits

    def stale(self) -> bool:
        s, adm = self.servo, self.adm
        views = self.bound_views
        return views is None or s.pd1 is not views[0] or adm.v_d is not views[1]

    def sync(self) -> None:
        """Pick up new gains, virtual-object parameters or a directly stepped/reset servo."""
        if self.synced_gains is not self.servo.effective_gains:
            self._coefficients()
        if self._adm_changed():
            self._admittance_coefficients()
        if self.stale():
            self.load()

    def step(self, p: np.ndarray, f: np.ndarray, f_d=0.0) -> np.ndarray:
        """(40) then (36)/(7): return ``τ(k)``; ``p_d``, ``sigma`` are left in attributes."""
        self.sync()
        if self.backend == "numba":
            out = np.empty((7, self.dof))
            sat = np.empty(self.dof, np.bool_)
            _kernel.control_into(self.CP, self.CS, np.ascontiguousarray(p, dtype=np.float64),
                                 np.ascontiguousarray(f, dtype=np.float64),
                                 _as_row(f_d, self.dof), out, sat)
            self.results = out
            s = self.servo
            s.sigma, s.tau_star = out[5], out[6]
            return out[2]
        return self.step_numpy(p, f, f_d)

    def step_numpy(self, p: np.ndarray, f: np.ndarray, f_d=0.0) -> np.ndarray:
        """:meth:`step` in numpy (the reference path; used when numba is missing)."""
        self.sync()
        H = self.H
        H[:, 1:] = H[:, :-1]  # lag shift: k-1 -> k-2 ...
        vd = self.vd
        vd *= self._ca
        vd -= self._cb * (f - f_d)  # (40a)
        if self._limited:  # the virtual object's own limits (controllers.admittance)
            np.clip(vd, -self._vmax, self._vmax, out=vd)
        np.add(H[G_PD, 1], self.dt * vd, out=H[G_PD, 0])  # (40b): p_d(k)
        if self._limited:
            pd = H[G_PD, 0]
            over, under = pd >= self._hi, pd <= self._lo
            np.clip(pd, self._lo, self._hi, out=pd)
            vd[(over & (vd > 0.0)) | (under & (vd < 0.0))] = 0.0
        np.subtract(H[G_PD, 0], p, out=H[G_E, 0])  # e(k)
        R = (self.hist_coef * self.hist).sum(axis=1)  # τ*, σ, a(k) without its τ term
        tau = np.minimum(np.maximum(R[0], self.tau_min), self.tau_max)  # (36d)
        np.multiply(self.gamma, tau, out=H[G_A, 0])
        H[G_A, 0] += R[2]  # (36e)
        self.results = (None, H[G_PD, 0].copy(), None, None, None, R[1], R[0])
        s = self.servo
        s.sigma, s.tau_star = R[1], R[0]
        return tau


def _as_row(f_d, dof: int) -> np.ndarray:
    """``f_d`` (scalar or array) as a contiguous float64 ``(dof,)`` array (no copy if it is)."""
    a = np.ascontiguousarray(f_d, dtype=np.float64)
    if a.shape != (dof,):
        a = np.ascontiguousarray(np.broadcast_to(a, (dof,)))
    return a
