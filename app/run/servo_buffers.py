"""The compiled joint servo's buffers by name: the rows of ``CP`` (coefficients) and ``CS``
(state) that :mod:`app.run.joint_servo_kernel` and :mod:`app.run.task_kernel` read.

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
