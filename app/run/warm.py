"""Fill numba's on-disk cache of every compiled kernel (``psmc-tuner warm``; run by .ci/setup).

Compiling every kernel takes about 45 s of CPU on a cold cache (the arm's alone 20 s); loading
them from numba's cache takes about a second. ``.ci/setup`` runs :func:`warm_all` once, so that the
first ``psmc-tuner`` answers quickly; ``psmc-tuner serve`` runs it too and, if the cache is
cold anyway (a new numba, a changed kernel, another CPU), says what it compiles and roughly
how long it has left (serve warms only :data:`APP_KERNELS`, the ones the web app calls).

A kernel module is any module of the package whose source has ``njit(cache=True)`` kernels
and a ``warm_up()`` that compiles them with the argument types the code passes (found by
reading the sources, so a new kernel module joins by itself); an optional
``WARM_UP_COLD_S`` gives its rough cold compile time in CPU seconds (the progress divides
what is left by the share of a core the compile gets).
"""

from __future__ import annotations

import importlib
import importlib.util
import threading
import time
from pathlib import Path
from typing import Callable

from plants import numba_cache

#: Packages searched for kernel modules, in the order their kernels compile.
PACKAGES = ("controllers", "plants", "app")
#: Cold compile estimate of a kernel module without ``WARM_UP_COLD_S``, per kernel [s].
DEFAULT_COLD_S_PER_KERNEL = 3.0
#: The kernel modules the web app's lanes call (``psmc-tuner serve`` warms these only;
#: tests/test_warm.py checks that nothing else compiles while the app runs).
APP_KERNELS = ("plants.arm_physics", "app.run.joint_servo_kernel", "app.run.task_kernel")


def kernel_modules() -> list[str]:
    """Names of the modules with cached numba kernels and a ``warm_up()``."""
    found = []
    for pkg in PACKAGES:
        spec = importlib.util.find_spec(pkg)
        if spec is None or not spec.submodule_search_locations:
            continue
        root = Path(next(iter(spec.submodule_search_locations)))
        for path in sorted(root.rglob("*.py")):
            text = path.read_text(encoding="utf-8", errors="replace")
            if "cache=True" in text and "\ndef warm_up(" in text:
                parts = path.relative_to(root).with_suffix("").parts
                found.append(".".join((pkg, *parts)))
    return found


def _say(msg: str) -> None:
    print(f"psmc-tuner: {msg}", flush=True)


def cold_kernels(module) -> list[str]:
    """Names of ``module``'s kernels that the next call would compile (not in the cache)."""
    return [k.__name__ for k in numba_cache.kernels_of(module) if not numba_cache.is_cached(k)]


def _timed(warm_up: Callable[[], object]) -> float:
    """Seconds ``warm_up()`` took, timed here (a module's own return value is not relied on:
    one that returned None crashed ``psmc-tuner warm`` on a cold cache)."""
    t0 = time.perf_counter()
    warm_up()
    return time.perf_counter() - t0


def warm_all(modules: list[str] | None = None, say: Callable[[str], None] = _say,
             tick: float = 10.0, quiet: bool = False) -> dict[str, float]:
    """Compile (or load from numba's cache) the kernels of ``modules`` (default: all kernel
    modules), reporting through ``say``: what is compiled and, every ``tick`` seconds, the
    time spent and roughly left. ``quiet``: say nothing when everything is cached.

    Returns the seconds each module's ``warm_up()`` took."""
    names = kernel_modules() if modules is None else list(modules)
    mods = [importlib.import_module(n) for n in names]
    if mods and not all(getattr(m, "AVAILABLE", True) for m in mods):
        say("numba is not available (or PSMC_TUNER_NUMBA=0): the numpy path runs, "
            "nothing to compile")
        return {}
    cold = {m.__name__: cold_kernels(m) for m in mods}
    total = {m.__name__: len(numba_cache.kernels_of(m)) for m in mods}
    estimate = {
        m.__name__: getattr(m, "WARM_UP_COLD_S", DEFAULT_COLD_S_PER_KERNEL * total[m.__name__])
        * len(cold[m.__name__]) / max(1, total[m.__name__])
        for m in mods
    }
    todo = [n for n in names if cold[n]]
    seconds: dict[str, float] = {}
    if not todo:
        t0 = time.perf_counter()
        for m in mods:
            seconds[m.__name__] = _timed(m.warm_up)
        if not quiet:
            where = sorted({str(numba_cache.cache_dir(k)) for m in mods
                            for k in numba_cache.kernels_of(m)})
            say(f"numba kernels: all {sum(total.values())} loaded from the cache in "
                f"{time.perf_counter() - t0:.1f} s ({', '.join(where)})")
        return seconds
    what = ", ".join(f"{n} ({len(cold[n])} of {total[n]})" for n in todo)
    say(f"compiling numba kernels: {what}; about {sum(estimate.values()):.0f} s of CPU on a "
        "cold cache, longer on a busy machine, once (then loaded from the cache in under "
        "a second)...")
    done = threading.Event()
    t_start = time.perf_counter()
    state = {"module": "", "wall": t_start, "cpu": time.process_time(), "after": 0.0}

    def ticker():
        while not done.wait(tick):
            wall, cpu = time.perf_counter(), time.process_time()
            name = state["module"]
            spent_cpu, spent_wall = cpu - state["cpu"], wall - state["wall"]
            share = min(1.0, max(0.05, spent_cpu / max(spent_wall, 1e-3)))  # of one core
            left_cpu = estimate.get(name, 0.0) - spent_cpu
            if left_cpu > 0:
                note = f"about {(left_cpu + state['after']) / share:.0f} s left"
            elif state["after"] > 0:
                note = f"longer than estimated, then about {state['after'] / share:.0f} s"
            else:
                note = "longer than estimated, nearly done"
            say(f"  ... {wall - t_start:.0f} s so far, compiling {name}: {note}")

    thread = threading.Thread(target=ticker, name="warm-ticker", daemon=True)
    thread.start()
    try:
        for i, m in enumerate(mods):
            state.update(module=m.__name__, wall=time.perf_counter(), cpu=time.process_time(),
                         after=sum(estimate[n.__name__] for n in mods[i + 1:]))
            seconds[m.__name__] = _timed(m.warm_up)
            if cold[m.__name__]:
                say(f"  {m.__name__}: {seconds[m.__name__]:.0f} s")
    finally:
        done.set()
        thread.join()
    say(f"numba kernels compiled in {time.perf_counter() - t_start:.0f} s and cached")
    return seconds


def main(argv: list[str] | None = None) -> int:
    """``psmc-tuner warm``: compile every kernel into numba's cache; exit status 0."""
    warm_all()
    return 0


__all__ = ["APP_KERNELS", "cold_kernels", "kernel_modules", "main", "warm_all"]
