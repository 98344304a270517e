"""The compiled kernels' buffers by name: the rows of the joint servo's ``CP`` (coefficients)
and ``CS`` (state), read by :mod:`app.run.joint_servo_kernel` and :mod:`app.run.task_kernel`,
and the slots of the task-space kernel's ``TP`` (parameters) and ``TS`` (state). The plant's
buffers (``PP``, ``EP``) are named in :mod:`plants.arm_buffers`.

One column per joint. ``CS`` holds the state :mod:`controllers` keeps, row for row (between
two samples, the values of the last one, i.e. the "k−1" of the next):

* the PSMC2 family (36): :data:`PSMC2_STATE`, the rows of ``PSMC2.scalar_state`` in its order:
  the proxy state ``a(k−1..k−3)`` (:data:`CS_A1`, :data:`CS_A2`, :data:`CS_A3`), ``p_d(k−1..k−2)``
  (:data:`CS_PD1`, :data:`CS_PD2`), ``e(k−1..k−2)`` (:data:`CS_E1`, :data:`CS_E2`);
* the saturated PID (7): :data:`SPID_STATE`, ``p_d(k−1..k−2)``, ``e(k−1)`` and the integral
  ``I(k−1)`` (:data:`CS_I`, the row of ``a(k−1)``);
* :data:`CS_V_D`: the virtual object's velocity ``v_d`` of (40a) (its ``p_d`` is ``CS_PD1``).

``CP`` holds the coefficients as the servos compute them (``coefficient_arrays``, copied, not
recomputed): :data:`PSMC2_ROWS` (Cs, C1, C2, C3 of (31)-(34), ``D = B + KT + LT²``, ``M/T²``,
``H/T``, ``J/T²``, ``2B + KT``, ``B``, ``F``) and :data:`CP_T2` (``T²`` of (36e)), or
:data:`SPID_ROWS` (``M/T²``, ``B/T``, ``K``, ``L``, ``F``; the first and last shared with the
PSMC2 family's), then :data:`CP_SPID` (1.0: the row's joint runs (7), 0.0: (36)),
:data:`CP_C_A` and :data:`CP_C_B` (the corrected (40a): ``v_d(k) = c_a v_d(k−1) − c_b (f − f_d)``),
:data:`CP_F_SAT` (``F (1 − 1e-12)``, the saturation flag's threshold), :data:`CP_T` (the sample
time), and the virtual object's own limits :data:`CP_P_MIN`, :data:`CP_P_MAX`,
:data:`CP_V_MAX` (``∓inf`` / ``inf`` for none; :mod:`controllers.admittance`). The kernels pass
these to the compiled laws of :mod:`app.run.control_laws_jit` (``psmc2_step``, ``spid_step``),
so a joint's τ, σ and state equal :mod:`controllers`' to the bit.

numba compiles these module-level integers in as constants: a name costs nothing.
"""

from __future__ import annotations

# -- CS: state rows ---------------------------------------------------------------------------
CS_A1 = 0  # a(k-1), the proxy state of (36e); SPID: the integral I(k-1)
CS_A2 = 1  # a(k-2)
CS_A3 = 2  # a(k-3)
CS_PD1 = 3  # p_d(k-1)
CS_PD2 = 4  # p_d(k-2)
CS_E1 = 5  # e(k-1)
CS_E2 = 6  # e(k-2)
CS_V_D = 7  # v_d of (40a)
N_CS = 8
CS_I = CS_A1  # SPID's integral I(k-1)
#: The rows of ``PSMC2.scalar_state`` and ``SPID.scalar_state``, in their order.
PSMC2_STATE = (CS_A1, CS_A2, CS_A3, CS_PD1, CS_PD2, CS_E1, CS_E2)
SPID_STATE = (CS_PD1, CS_PD2, CS_E1, CS_I)

# -- CP: coefficient rows ---------------------------------------------------------------------
CP_CS = 0  # Cs of (31)
CP_C1 = 1  # C1 of (32)
CP_C2 = 2  # C2 of (33)
CP_C3 = 3  # C3 of (34)
CP_D = 4  # B + KT + LT², the (36e) denominator
CP_M_T2 = 5  # M/T² (both laws)
CP_H_T = 6  # H/T
CP_J_T2 = 7  # J/T²
CP_E1 = 8  # 2B + KT of (36e)
CP_B = 9  # B of (36e)
CP_F = 10  # the bound F (both laws)
CP_T2 = 11  # T² of (36e)
CP_B_T = 12  # SPID: B/T
CP_K = 13  # SPID: K
CP_L = 14  # SPID: L
CP_SPID = 15  # 1.0: the saturated PID (7); 0.0: the PSMC2 family (36)
CP_C_A = 16  # c_a of (40a)
CP_C_B = 17  # c_b of (40a)
CP_F_SAT = 18  # F (1 - 1e-12), the saturation flag's threshold
CP_T = 19  # the sample time T [s]
CP_P_MIN = 20  # the virtual object's lower position limit
CP_P_MAX = 21  # its upper position limit
CP_V_MAX = 22  # its speed limit
N_CP = 23
#: The rows of ``PSMC2.coefficient_arrays`` and ``SPID.coefficient_arrays``, in their order.
PSMC2_ROWS = (CP_CS, CP_C1, CP_C2, CP_C3, CP_D, CP_M_T2, CP_H_T, CP_J_T2, CP_E1, CP_B, CP_F)
SPID_ROWS = (CP_M_T2, CP_B_T, CP_K, CP_L, CP_F)

#: Rows of a lane's control buffer ``C``: CP, then CS, then the desired force f_d.
N_C = N_CP + N_CS + 1

# -- the task-space kernel (app.run.task_kernel): TP parameters, TS state ---------------------
# TP (N_TP,): the virtual object's corrected (40a) per axis (translation x, y, z, then rotation),
# the IK's damping and hold tolerances, the grasp offset and the largest errors a step acts on.
TP_C_A = 0  # 6 slots: c_a of (40a) per axis
TP_C_B = 6  # 6 slots: c_b of (40a) per axis
TP_T = 12  # the sample time [s]
TP_LAMBDA_MAX = 13  # the largest damping λ of the damped least squares
TP_EPS = 14  # ε: the σ_min below which the damping grows
TP_HOLD_TRANSLATION = 15  # hold tolerance [m]
TP_HOLD_ROTATION = 16  # hold tolerance [rad]
TP_GRASP = 17  # 3 slots: the grasp offset r [m] in the object's axes
TP_MAX_TRANSLATION = 20  # the largest translation error [m] a step acts on
TP_MAX_ROTATION = 21  # the largest rotation error [rad] a step acts on
N_TP = 24
# TS (N_TS,): the virtual object's pose and twist, the IK's warm start and its last figures.
TS_X_D = 0  # 3 slots: x_d [m]
TS_R_D = 3  # 9 slots: R_d, row major
TS_V_D = 12  # 3 slots: v_d [m/s]
TS_W_D = 15  # 3 slots: ω_d [rad/s], world axes
TS_IK_VECTOR = 18  # 6 slots: the inverse iteration's vector (σ_min of J Jᵀ), warm start
TS_HELD = 24  # 1 when the object was held this sample, else 0
TS_SCALED = 25  # 1 when the IK step was velocity-scaled, else 0
TS_LAMBDA = 26  # the damping λ used
TS_SIGMA_MIN = 27  # the σ_min estimate
TS_N_LIMITED = 28  # joints on a limit
TS_RESIDUAL = 29  # ‖residual‖ of the IK
N_TS = 30
