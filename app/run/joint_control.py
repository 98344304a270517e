"""The joint-space control of one arm lane: admittance (40) + servo (36)/(7) for all joints,
as one compiled call or its numpy twin (moved from :mod:`app.run.arm_lanes`, whose lanes
step it; the task-space lanes of :mod:`app.run.task_space` use it too)."""

from __future__ import annotations

import numpy as np

from app.run import joint_servo_kernel as _kernel
from app.run import kernel_buffers as kb
from controllers import SPID
from plants import numba_cache


class JointControl:
    """Admittance (40) + servo (36)/(7) for all joints of one lane: one compiled call
    (:func:`app.run.joint_servo_kernel.control_into`, backend ``"numba"``) or a dozen numpy calls
    (:meth:`step_numpy`, backend ``"numpy"``).

    The same laws as :class:`controllers.Admittance` and the lead's servos, on their own
    coefficients and state, laid out for the compiled kernels: the state the servo keeps
    (``a1, a2, a3, pd1, pd2, e1, e2``, SPID's ``pd1, pd2, e1, integral``) and the virtual
    object's ``v_d`` are rows of ``CS`` (8, dof), the servo's ``coefficient_arrays`` (and
    ``T2``) and the admittance's rows of ``CP`` (23, dof) (rows named in
    :mod:`app.run.kernel_buffers`); ``CP``, ``CS`` and the desired force row ``fd`` are views of
    one array ``C``, the control buffer of :func:`app.run.joint_servo_kernel.lane_sample`. The
    kernel calls the compiled laws of :mod:`app.run.control_laws_jit` per joint, so τ, σ and
    the state equal the servo's own ``step`` to the bit; :meth:`step_numpy` is that ``step``
    (and ``Admittance.step``) itself.

    The servo and the admittance stay the source of truth for gains and parameters: a new
    ``servo.gains`` or ``admittance.set_params`` is picked up at the next step (identity
    check), and after each step ``servo.a1 ... e2`` / ``admittance.p_d, v_d`` are views of
    this state. If someone steps or resets them directly, the kernel reloads from them.

    What the lanes (:mod:`app.run.arm_lanes`, :mod:`app.run.task_space`) read besides
    ``C``, ``CP``, ``CS`` and ``fd``: ``synced_gains`` (the ``effective_gains`` the
    coefficients were built from), ``stale()`` (the servo's or admittance's state arrays were
    replaced), ``bound_views`` and ``adm_params`` (what :meth:`sync` bound), ``results`` (the
    last step's rows: p_d 1, σ 5, τ* 6; a lane sets it to its output block), and
    ``tau_sat``, the saturation flag's threshold ``F (1 − 1e-12)``.
    """

    def __init__(self, servo, admittance, backend: str | None = None) -> None:
        self.servo, self.adm = servo, admittance
        if backend is None:
            backend = "numba" if _kernel.AVAILABLE else "numpy"
        # "numba": app.run.joint_servo_kernel.control_into; "numpy": step_numpy
        self.backend = backend
        if backend == "numba":
            numba_cache.warm_once(_kernel)  # compile, or load from the cache, once per process
        self.spid = isinstance(servo, SPID)
        self.dt = float(servo.dt)
        self.dof = int(servo.dof)
        self.synced_gains = None
        self.adm_params = (None, None, None)
        # numba layout (app.run.joint_servo_kernel.control_into): coefficients CP, state CS and the
        # desired force fd, views of one array C (what app.run.joint_servo_kernel.lane_sample reads)
        self.C = np.zeros((_kernel.N_C, self.dof))
        self.CP = self.C[: _kernel.N_CP]
        self.CP[kb.CP_T] = self.dt
        self.CS = self.C[_kernel.N_CP : _kernel.N_CP + _kernel.N_CS]
        self.fd = self.C[_kernel.N_CP + _kernel.N_CS]
        # the lanes' output block (app.run.joint_servo_kernel.lane_sample)
        self.out_shape = (8, self.dof)
        self.vd = self.CS[kb.CS_V_D]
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
        """The servo's coefficients, as it computed them, into ``CP``'s rows of its law."""
        s, CP, d = self.servo, self.CP, self.dof
        rows = kb.SPID_ROWS if self.spid else kb.PSMC2_ROWS
        for row, value in zip(rows, s.coefficient_arrays):
            CP[row] = np.broadcast_to(value, (d,))
        if not self.spid:
            CP[kb.CP_T2] = s.T2
        CP[kb.CP_SPID] = 1.0 if self.spid else 0.0
        self.tau_sat = CP[kb.CP_F] * (1 - 1e-12)
        CP[kb.CP_F_SAT] = self.tau_sat
        self.synced_gains = s.effective_gains

    def _admittance_coefficients(self) -> None:
        adm = self.adm
        m = np.broadcast_to(np.asarray(adm.m, float), (self.dof,))
        b = np.broadcast_to(np.asarray(adm.b, float), (self.dof,))
        den = m + b * self.dt
        self.CP[kb.CP_C_A], self.CP[kb.CP_C_B] = m / den, self.dt / den
        self.CP[kb.CP_P_MIN], self.CP[kb.CP_P_MAX], self.CP[kb.CP_V_MAX] = adm.limits
        self.adm_params = (adm.m, adm.b, adm.limits)

    # -- state -------------------------------------------------------------------------
    def load(self) -> None:
        """Copy the servo's and the admittance's state in (after their reset or step)."""
        s, CS = self.servo, self.CS
        # copied out first: after the servo's own step its pd2, a2, ... are the old views of
        # these rows, which the new values would overwrite before they are read
        if self.spid:
            CS[list(kb.SPID_STATE)] = np.array([s.pd1, s.pd2, s.e1, s.integral])
        else:
            CS[list(kb.PSMC2_STATE)] = np.array([s.a1, s.a2, s.a3, s.pd1, s.pd2, s.e1, s.e2])
        self.vd[:] = self.adm.v_d
        self._export()

    def _export(self) -> None:
        """Point the servo's and admittance's state at this kernel's arrays (views).

        Between steps the rows hold sample k, i.e. the servo's ``a1, pd1, e1`` ("k-1" for
        the next step); the kernel ages them in place as it steps.
        """
        s, adm, CS = self.servo, self.adm, self.CS
        if self.spid:
            s.pd1, s.pd2, s.e1, s.integral = (CS[row] for row in kb.SPID_STATE)
        else:
            s.a1, s.a2, s.a3, s.pd1, s.pd2, s.e1, s.e2 = (CS[row] for row in kb.PSMC2_STATE)
        adm.p_d, adm.v_d = s.pd1, self.vd  # p_d(k-1) of the servo is the object's p_d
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
        """:meth:`step` in numpy (the reference path; used when numba is missing): the
        admittance's and the servo's own ``step``, then their new state copied in."""
        self.sync()
        p_d = self.adm.step(f, f_d)  # (40)
        tau = self.servo.step(p_d, p)  # (36) / (7)
        s = self.servo
        self.results = (None, p_d.copy(), None, None, None, s.sigma, s.tau_star)
        self._absorb()  # the new state into CS, the objects' state views of it again
        return tau

    def _absorb(self) -> None:
        """:meth:`load` after the servo's own step, without the copies: that step shifts its
        state by reference (``a3, a2, a1 = a2, a1, a``), so each older lag is still the view
        of the next newer row; written oldest first, every row is read before it is
        overwritten."""
        s, CS = self.servo, self.CS
        if self.spid:
            CS[kb.CS_I] = s.integral
            CS[kb.CS_E1] = s.e1
            CS[kb.CS_PD2] = s.pd2
            CS[kb.CS_PD1] = s.pd1
        else:
            CS[kb.CS_E2] = s.e2
            CS[kb.CS_E1] = s.e1
            CS[kb.CS_PD2] = s.pd2
            CS[kb.CS_PD1] = s.pd1
            CS[kb.CS_A3] = s.a3
            CS[kb.CS_A2] = s.a2
            CS[kb.CS_A1] = s.a1
        self.vd[:] = self.adm.v_d
        self._export()


def _as_row(f_d, dof: int) -> np.ndarray:
    """``f_d`` (scalar or array) as a contiguous float64 ``(dof,)`` array (no copy if it is)."""
    a = np.ascontiguousarray(f_d, dtype=np.float64)
    if a.shape != (dof,):
        a = np.ascontiguousarray(np.broadcast_to(a, (dof,)))
    return a
