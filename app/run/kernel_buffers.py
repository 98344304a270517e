"""The compiled kernels' buffers by name: the rows of the joint servo's ``CP`` (coefficients)
and ``CS`` (state), read by :mod:`app.run.joint_servo_kernel` and :mod:`app.run.task_kernel`,
and the slots of the task-space kernel's ``TP`` (parameters) and ``TS`` (state). The plant's
buffers (``PP``, ``EP``) are named in :mod:`plants.arm_buffers`.

The state of a lane's servo (36)/(7) and virtual object (40), per joint (one column each), is
the history ``H[group, lag]`` of three groups at lags 0-3, stored in the rows
``group * N_LAGS + lag`` of ``CS``, then the virtual object's velocity ``v_d``:

* :data:`CS_A`: the proxy state ``a`` of (36e) (SPID: its integral ``I``), lags 0-3;
* :data:`CS_PD`: the desired position ``p_d``, lags 0-3;
* :data:`CS_E`: the error ``e = p_d − p``, lags 0-3;
* :data:`CS_V_D`: ``v_d`` of (40a).

``CP`` holds, for each output ``o`` of the servo, the coefficient of every history entry in
rows ``o * N_HIST + group * N_LAGS + lag`` (:data:`CP_TAU_STAR`: τ* of (36c), :data:`CP_SIGMA`:
σ of (36b), :data:`CP_A`: a(k) of (36e) without its τ term), then single rows: :data:`CP_GAMMA`
(the τ term of (36e)), :data:`CP_F` and :data:`CP_NEG_F` (the bounds of (36d)),
:data:`CP_C_A` and :data:`CP_C_B` (the corrected (40a): ``v_d(k) = c_a v_d(k−1) − c_b (f − f_d)``),
:data:`CP_F_SAT` (``F (1 − 1e-12)``, the saturation flag's threshold), :data:`CP_T` (the sample
time), and the virtual object's own limits :data:`CP_P_MIN`, :data:`CP_P_MAX`,
:data:`CP_V_MAX` (``∓inf`` / ``inf`` for none; :mod:`controllers.admittance`).

numba compiles these module-level integers in as constants: a name costs nothing.
"""

from __future__ import annotations

#: Groups of the history, and its depth.
G_A, G_PD, G_E = 0, 1, 2
N_LAGS = 4
N_HIST = 3 * N_LAGS  # rows of the history in CS, and of each output's block in CP

# -- CS: state rows ---------------------------------------------------------------------------
CS_A = G_A * N_LAGS
CS_PD = G_PD * N_LAGS
CS_E = G_E * N_LAGS
CS_V_D = N_HIST
N_CS = N_HIST + 1

#: Outputs of the coefficient tensor (the first index of ``JointControl``'s ``C``).
O_TAU_STAR, O_SIGMA, O_A = 0, 1, 2

# -- CP: coefficient rows ---------------------------------------------------------------------
CP_TAU_STAR = O_TAU_STAR * N_HIST
CP_SIGMA = O_SIGMA * N_HIST
CP_A = O_A * N_HIST
CP_GAMMA = 3 * N_HIST
CP_F = CP_GAMMA + 1
CP_NEG_F = CP_GAMMA + 2
CP_C_A = CP_GAMMA + 3
CP_C_B = CP_GAMMA + 4
CP_F_SAT = CP_GAMMA + 5
CP_T = CP_GAMMA + 6
CP_P_MIN = CP_GAMMA + 7
CP_P_MAX = CP_GAMMA + 8
CP_V_MAX = CP_GAMMA + 9
N_CP = CP_GAMMA + 10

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
