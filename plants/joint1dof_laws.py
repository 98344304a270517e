"""The 1-DOF joint's per-substep laws as inline numba helpers, for the compiled runners.

:class:`plants.joint1dof.Joint1DOF` (plain Python, the reference) writes the contact and hand
laws out in its own scalar step; the compiled batch of :mod:`app.run.batch1dof` calls them
here, so that the compiled copy is written once (``tests/test_batch1dof.py`` holds the batch
equal to the plant, bit for bit). The Coulomb step is one source for both languages:
:func:`plants.coulomb.coulomb_velocity`, plain Python (in a module of its own, so that the
plant loads no numba), which the plant calls and :func:`coulomb_step` compiles.
``inline="always"``: each is part of its caller's code (a caller declares this file and
``plants/coulomb.py`` in ``plants.numba_cache.depends_on``); :func:`warm_up` compiles them
alone too.
"""

from __future__ import annotations

import time

try:  # always numba, as app.run.batch1dof, its caller (not plants.jit's stand-in)
    from numba import njit
except ImportError:  # pragma: no cover - without numba: the Python plant still imports this
    from plants.jit import njit

from plants.coulomb import coulomb_velocity


@njit(cache=True, inline="always", error_model="numpy")
def contact_force(surface, p, v, c3, ex, ks, ds):
    """``f_env`` [N], the force from the robot to the environment at ``p`` [rad], ``v``: the
    pole's spring-damper (``c3 = 0``) or the rubber sheet's ``c3 x^ex + ks x`` of Fig. 4(b),
    with depth ``x = surface − p``, damped by ``ds``; it only pushes (``f_env ≤ 0``)."""
    x = surface - p
    if x > 0.0:
        push = (c3 * x**ex + ks * x if c3 != 0.0 else ks * x) - ds * v
        return -push if push > 0.0 else 0.0
    return 0.0


@njit(cache=True, inline="always", error_model="numpy")
def hand_force(Kh, Dh, cap, target, p, v):
    """The hand's spring-damper force on the joint toward ``target``, capped to ``±cap``."""
    hf = Kh * (target - p) - Dh * v
    return cap if hf > cap else (-cap if hf < -cap else hf)


#: :func:`coulomb_velocity` compiled: one source for both languages.
coulomb_step = njit(cache=True, inline="always", error_model="numpy")(coulomb_velocity)


#: Rough CPU seconds to compile these helpers alone on a cold cache (app/run/warm.py).
WARM_UP_COLD_S = 1.0


def warm_up() -> float:
    """Compile (or load from numba's cache) the helpers alone, on floats; seconds taken."""
    t0 = time.perf_counter()
    contact_force(0.0, -0.1, 0.0, 0.0, 1.0, 1.0, 1.0)
    hand_force(1.0, 1.0, 1.0, 0.0, 0.1, 0.0)
    coulomb_step(1.0, 0.0, 1e-3, 1.0, 1e-3, 1.0)
    return time.perf_counter() - t0
