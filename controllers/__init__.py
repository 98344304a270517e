"""Discrete-time control laws of Kikuuwe's PSMC2 paper, pure numpy.

>>> from controllers import Gains, make_controller, VARIANTS, Admittance
>>> from controllers import CartesianAdmittance  # the task-space virtual object
"""

from __future__ import annotations

import numpy as np

from .admittance import Admittance
from .base import RETUNE_MODES, Servo
from .cartesian import CartesianAdmittance, exp3, log3, torque_about_tool
from .errors import PsmcError
from .gains import GAIN_FIELDS, GainError, Gains, GainWarning, check_dt
from .psmc2 import PSMC, PSMC2, PSMC2AFF, PSMCAFF, PSMC2NoAFF, psmc2_coefficients
from .spid import SPID, SPIDNoAFF

VARIANTS = ("psmc2+aff", "psmc2", "psmc+aff", "psmc", "spid+aff", "spid")

_CLASSES: dict[str, type[Servo]] = {
    "psmc2+aff": PSMC2AFF,
    "psmc2": PSMC2NoAFF,
    "psmc+aff": PSMCAFF,
    "psmc": PSMC,
    "spid+aff": SPID,
    "spid": SPIDNoAFF,
}

#: Human labels, as the paper writes them.
LABELS = {
    "psmc2+aff": "PSMC2+AFF",
    "psmc2": "PSMC2",
    "psmc+aff": "PSMC+AFF",
    "psmc": "PSMC",
    "spid+aff": "SPID+AFF",
    "spid": "SPID",
}


def make_controller(variant: str, gains: Gains, dt: float = 1e-3, dof: int = 1,
                    retune: str = "paper") -> Servo:
    """Build one of the six schemes of Sec. V-A.

    Args:
        variant: one of :data:`VARIANTS`.
        gains: the gains; the variant forces M and/or J to 0 as in docs/errata.md's table.
        dt: sample time T in [s].
        dof: number of joints (last axis of the state).
        retune: ``"paper"`` or ``"bumpless"``, what a live gain change does
            (:mod:`controllers.retune`).

    Raises:
        ValueError: unknown variant (the message names the valid ones) or bad gains.
    """
    try:
        cls = _CLASSES[variant]
    except (KeyError, TypeError):
        raise ValueError(
            f"unknown variant {variant!r}; valid variants are: {', '.join(VARIANTS)}"
        ) from None
    ctrl = cls(gains, dt, dof)
    ctrl.set_retune(retune)
    ctrl.variant = variant  # type: ignore[attr-defined]
    # Start at rest in the state shape the gains imply: (dof,), or (batch, dof) when the
    # gains are per batch row, so a batch of parameter sets can step at once.
    try:
        shape = np.broadcast_shapes((int(dof),), *(np.shape(v) for v in gains.as_dict().values()))
    except ValueError:
        shape = (int(dof),)  # reset() then names the gain that does not fit
    ctrl.reset(np.zeros(shape), np.zeros(shape))
    return ctrl


__all__ = [
    "Admittance",
    "CartesianAdmittance",
    "GAIN_FIELDS",
    "GainError",
    "GainWarning",
    "Gains",
    "LABELS",
    "PSMC",
    "PSMC2",
    "PSMC2AFF",
    "PSMC2NoAFF",
    "PSMCAFF",
    "PsmcError",
    "RETUNE_MODES",
    "SPID",
    "SPIDNoAFF",
    "Servo",
    "VARIANTS",
    "check_dt",
    "exp3",
    "log3",
    "make_controller",
    "psmc2_coefficients",
    "torque_about_tool",
]
