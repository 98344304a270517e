"""numba's on-disk cache of the compiled kernels: is a kernel cached, and stale code across files.

``numba.njit(cache=True)`` stores each kernel's machine code next to its source
(``__pycache__``, else the user's cache directory, or ``NUMBA_CACHE_DIR``) under a stamp of
*its own* source file. A kernel that calls kernels of another file has their code compiled in,
and numba's documentation says that a change in that other file is not noticed: the old code
would keep running. :func:`depends_on` adds those files to the stamp, so that numba itself
finds the cache stale and recompiles.

Both functions read numba's cache objects (``dispatcher._cache._cache_file``, numba 0.60-0.68;
tests/test_warm.py fails if a numba release moves them).
"""

from __future__ import annotations

import hashlib
from pathlib import Path


def _cache_file(kernel):
    """numba's index/data file object of a ``cache=True`` kernel (None: not a cached kernel)."""
    cache = getattr(kernel, "_cache", None)
    return getattr(cache, "_cache_file", None)


def kernels_of(module) -> list:
    """The ``cache=True`` numba kernels defined in ``module`` (by name order)."""
    return [
        obj for name, obj in sorted(vars(module).items())
        if _cache_file(obj) is not None
        and getattr(getattr(obj, "py_func", None), "__module__", None) == module.__name__
    ]


def depends_on(kernels, *sources) -> None:
    """Make numba's cache of ``kernels`` stale whenever one of ``sources`` (files or modules
    whose kernels they call) changes; call it right after defining them, before their first
    call. A no-op for plain functions (numba missing)."""
    files = [Path(getattr(s, "__file__", s)) for s in sources]
    digest = hashlib.sha256()
    for f in files:
        digest.update(hashlib.sha256(f.read_bytes()).digest())
    extra = digest.hexdigest()
    for k in kernels:
        cf = _cache_file(k)
        if cf is not None:
            cf._source_stamp = (cf._source_stamp, extra)


def cache_dir(kernel) -> Path | None:
    """Where numba keeps ``kernel``'s cache (None: not a cached kernel)."""
    cf = _cache_file(kernel)
    return None if cf is None else Path(cf._cache_path)


def is_cached(kernel) -> bool:
    """True if numba's cache holds machine code of ``kernel`` for this source (and the files
    given to :func:`depends_on`), this numba and this CPU: the next call loads, not compiles."""
    cf = _cache_file(kernel)
    if cf is None:
        return False
    try:
        index = cf._load_index()  # {} when missing, of another numba or another source
    except Exception:  # a torn or foreign file: numba recompiles too
        return False
    if not index:
        return False
    try:
        magic = kernel.targetctx.codegen().magic_tuple()
    except Exception:
        return True
    return any(isinstance(key, tuple) and len(key) > 1 and key[1] == magic for key in index)


__all__ = ["cache_dir", "depends_on", "is_cached", "kernels_of"]


#: Seconds each module's ``warm_up()`` took, by module name, once it ran in this process.
WARM_SECONDS: dict[str, float] = {}


def warm_once(module) -> float:
    """``module.warm_up()`` (compile, or load from the cache, its kernels) once per process.

    Returns the seconds the first call took (every later call returns the same number at
    once). The one place a lane or a plant remembers that its kernels are warm.
    """
    name = module.__name__
    if name not in WARM_SECONDS:
        WARM_SECONDS[name] = float(module.warm_up())
    return WARM_SECONDS[name]
