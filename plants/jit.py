"""numba's ``njit``, or a stand-in that leaves the functions plain Python when numba cannot be
imported or ``PSMC_TUNER_NUMBA=0`` is set (then :data:`AVAILABLE` is False, and the plants
keep their numpy paths). Moved from :mod:`plants.arm_physics`, for every kernel file of
``plants/``.
"""

from __future__ import annotations

import os

try:
    if os.environ.get("PSMC_TUNER_NUMBA", "1") == "0":
        raise ImportError("disabled by PSMC_TUNER_NUMBA=0")
    from numba import njit

    AVAILABLE = True
except ImportError:  # pragma: no cover - exercised only without numba
    AVAILABLE = False

    def njit(*args, **kwargs):  # type: ignore[no-redef]
        """Stand-in: the functions stay plain Python (never called by plants.arm)."""
        if args and callable(args[0]):
            return args[0]
        return lambda f: f


__all__ = ["AVAILABLE", "njit"]
