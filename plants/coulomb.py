"""The Coulomb step of relation (4), plain Python: one source for the plant and the kernels.

:class:`plants.joint1dof.Joint1DOF` calls :func:`coulomb_velocity` as it stands;
:mod:`plants.joint1dof_laws` compiles it for the kernels (``coulomb_step``). It sits apart from
those laws so that importing the plant does not load numba (``preset check`` stays light,
``tests/test_imports_at_top.py``).
"""

from __future__ import annotations


def coulomb_velocity(M: float, v: float, h: float, u: float, hb: float, den: float) -> float:
    """(5) over one substep ``h`` with the Coulomb friction of relation (4): the velocity after
    it, from the momentum ``q = M v + h u`` against the friction impulse bound ``hb = h F_c``
    (``den = M + h c``: viscous friction implicit); 0 exactly while ``|q| <= hb``. Plain
    Python: :class:`plants.joint1dof.Joint1DOF` calls it as it stands (its ``_step_inline``
    inlines it for speed: a call costs ~20 % there), the kernels as :func:`coulomb_step`."""
    q = M * v + h * u
    if q > hb:
        return (q - hb) / den
    if q < -hb:
        return (q + hb) / den
    return 0.0
