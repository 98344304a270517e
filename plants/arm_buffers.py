"""The arm's kernel buffers by name: the rows of ``PP`` and the slots of ``EP``.

The compiled physics (:mod:`plants.arm_physics`) reads flat float64 arrays, as numba wants
them; these names say what each row or slot holds, so that no kernel reads ``EP[24]``. numba
treats module-level integers as compile-time constants, so a named index costs nothing.

``PP`` (:data:`N_PP`, max(nv, 8)): plant parameters, one row per quantity, one column per
joint (``n`` = the moving joints, first ``n`` columns; ``nv`` = all joints):

========================  =====================================================
:data:`PP_COULOMB`        ``h F_c`` of the moving joints (first ``n``) [N·m·s]
:data:`PP_VISCOUS`        ``h D`` [N·m·s/rad · s]
:data:`PP_LOWER`          lower position limit [rad]
:data:`PP_UPPER`          upper position limit [rad]
:data:`PP_ACTIVE`         indices of the moving joints, as floats (first ``n``)
:data:`PP_SCALARS`        scalars, in columns :data:`PS_H` (the sample time ``h``),
                          :data:`PS_LIMIT_STIFFNESS`, :data:`PS_LIMIT_DAMPING`,
                          :data:`PS_CHECK_LIMITS` (1: soft limits on),
                          :data:`PS_FRICTIONLESS` (1: no Coulomb friction)
========================  =====================================================

``EP`` (:data:`N_EP`,): the interaction, the environment, the hand and the ground:

* :data:`EP_KIND` is one of :data:`ENV_NONE`, :data:`ENV_WALL`, :data:`ENV_POLE` or
  :data:`ENV_GIVEN` (a force computed in Python, in :data:`EP_F_GIVEN` ... + 3);
* :data:`EP_LAW` (:data:`LAW_LINEAR` or :data:`LAW_RUBBER`, Fig. 4(b)), :data:`EP_STIFFNESS`,
  :data:`EP_DAMPING` of the wall or pole;
* the wall: a point (:data:`EP_WALL_POINT` ... + 3) and its normal (:data:`EP_WALL_NORMAL`
  ... + 3); the pole: its centre (:data:`EP_POLE_CENTER` ... + 2), pole radius + tool radius
  (:data:`EP_POLE_REACH`) and its height range (:data:`EP_POLE_Z_MIN`, :data:`EP_POLE_Z_MAX`);
* :data:`EP_HAND_ON` (1 while the hand holds the tool), :data:`EP_HAND_STIFFNESS`,
  :data:`EP_HAND_DAMPING`, :data:`EP_HAND_MAX_FORCE`;
* the ground plane (:class:`plants.task_env.PlaneWall`'s linear law, normal +z):
  :data:`EP_GROUND_ON`, :data:`EP_GROUND_HEIGHT` (the tool point's plane),
  :data:`EP_GROUND_STIFFNESS`, :data:`EP_GROUND_DAMPING`, :data:`EP_GROUND_FIRST_ROW` (the
  first chain row whose joint origin meets it) and :data:`EP_GROUND_LINK_HEIGHT` (height + the
  links' radius: the joint origins' plane).
"""

from __future__ import annotations

import numpy as np

# -- PP: plant parameters, rows ---------------------------------------------------------------
PP_COULOMB = 0
PP_VISCOUS = 1
PP_LOWER = 2
PP_UPPER = 3
PP_ACTIVE = 4
PP_SCALARS = 5
N_PP = 6
#: Columns of the row PP_SCALARS.
PS_H = 0
PS_LIMIT_STIFFNESS = 1
PS_LIMIT_DAMPING = 2
PS_CHECK_LIMITS = 3
PS_FRICTIONLESS = 4

# -- EP: the interaction, slots ---------------------------------------------------------------
EP_KIND = 0
EP_LAW = 1
EP_STIFFNESS = 2
EP_DAMPING = 3
EP_WALL_POINT = 4  # 3 slots
EP_WALL_NORMAL = 7  # 3 slots
EP_POLE_CENTER = 10  # 2 slots
EP_POLE_REACH = 12
EP_POLE_Z_MIN = 13
EP_POLE_Z_MAX = 14
EP_F_GIVEN = 16  # 3 slots
EP_HAND_ON = 19
EP_HAND_STIFFNESS = 20
EP_HAND_DAMPING = 21
EP_HAND_MAX_FORCE = 22
EP_GROUND_ON = 24
EP_GROUND_HEIGHT = 25
EP_GROUND_STIFFNESS = 26
EP_GROUND_DAMPING = 27
EP_GROUND_FIRST_ROW = 28
EP_GROUND_LINK_HEIGHT = 29
N_EP = 32

#: Values of EP[EP_KIND].
ENV_NONE, ENV_WALL, ENV_POLE, ENV_GIVEN = 0.0, 1.0, 2.0, 3.0
#: Values of EP[EP_LAW].
LAW_LINEAR, LAW_RUBBER = 0.0, 1.0


def dummy_plant_buffers(nv: int = 2) -> dict[str, np.ndarray]:
    """Small valid buffers of a plant with ``nv`` revolute joints about z in a chain, all
    moving, for the warm-ups that compile the kernels with the types the lanes pass:
    ``PP``, ``act``, ``X`` (4, nv) and ``Xn``, ``M``, ``JF`` (2, nv), ``KIN`` (nv, 18),
    ``FP`` (12,), ``J`` (3, nv), ``EP``, ``OB`` (6, 3)."""
    PP = np.zeros((N_PP, 8))
    PP[PP_COULOMB, :nv] = 1e-3
    PP[PP_LOWER, :nv], PP[PP_UPPER, :nv] = -1.0, 1.0
    PP[PP_SCALARS, PS_H] = 1e-3
    act = np.arange(nv)
    PP[PP_ACTIVE, :nv] = act
    X = np.zeros((4, nv))
    KIN = np.zeros((nv, 18))
    KIN[:, 0] = np.arange(nv) - 1
    KIN[:, 1] = act
    KIN[:, 2] = 2.0
    KIN[:, 3:12] = np.eye(3).reshape(9)
    KIN[:, 17] = 1.0
    FP = np.zeros(12)
    FP[:9] = np.eye(3).reshape(9)
    return {"PP": PP, "act": act, "X": X, "Xn": np.empty_like(X), "M": np.eye(nv),
            "JF": np.zeros((2, nv)), "KIN": KIN, "FP": FP, "J": np.empty((3, nv)),
            "EP": np.zeros(N_EP), "OB": np.empty((6, 3))}


class ArmBuffers:
    """The arrays an :class:`plants.arm.Arm` keeps its state, parameters and outputs in,
    public so that the lanes (:mod:`app.run.arm_lanes`, :mod:`app.run.task_space`) can pack
    them into their own buffer and hand them to the compiled kernels; ``arm.buffers``.

    A field may be replaced (not only edited) by the arm and by a lane: a step makes a new
    ``X``, a lane's pack makes every array a view of its one buffer. Read a field at the
    time of use; an ``is`` test against a kept reference tells whether it was replaced.

    ==============  ============================================================================
    ``X``           the state (4, nv): rows q [rad], v [rad/s], the Coulomb impulse λ of the
                    last step on the moving joints [N·m·s], and the active-set signs
    ``PP``          plant parameters (:data:`N_PP`, max(nv, 8)), rows ``PP_*`` above
    ``EP``          interaction parameters (:data:`N_EP`,), slots ``EP_*`` above
    ``ep_key``      ``(environment, hand params)`` that ``EP`` was built from: ``EP`` is stale
                    when either is not the arm's (see ``Arm.interaction_params``)
    ``O``           outputs (6, 3): tool point [m], its velocity [m/s], f_hand, f_env, f_true,
                    f_sensor [N]
    ``JF``          (2, nv): row 0 the joint torque of the environment and ground [N·m],
                    row 1 Jᵀ f_sensor [N·m]
    ``J6``          the tool's world-aligned Jacobian (6, nv), translation first
    ``KIN``, ``FP`` the kinematic chain of :func:`plants.arm_physics.kinematic_chain`
                    ((rows, 18) and (12,)), None for a chain the kernels do not know or on the
                    numpy backend
    ``act``         the moving joints' indices, int64 (dof,)
    ``status``      the last compiled step's status bits (bit 0: finite, bit 1: at rest),
                    None when the state was set from Python since
    ``zero_nv``     zeros (nv,): ``n(q, v)`` of a gravity-free arm at rest
    ``no_target``   zeros (3,): the hand target passed while the hand holds nothing
    ==============  ============================================================================
    """

    __slots__ = ("X", "PP", "EP", "ep_key", "O", "JF", "J6", "KIN", "FP", "act", "status",
                 "zero_nv", "no_target")

    def __init__(self) -> None:
        for name in self.__slots__:
            setattr(self, name, None)
