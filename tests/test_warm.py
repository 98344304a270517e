"""numba's on-disk cache: every kernel is cached and warmed, the cache is found from any
directory, rebuilt when a kernel's file (or a file it calls into) changes, and a cold start
says what it compiles (app/run/warm.py, plants/numba_cache.py)."""

from __future__ import annotations

import importlib
import os
import pkgutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from app.run import warm
from app.server import app as server_app
from plants import arm_physics, numba_cache

numba = pytest.importorskip("numba")
ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("controllers", "plants", "app")


#: Plain-Python modules whose function a module of kernels compiles (and warms): the plant
#: calls the source as it stands and must not load numba. module -> the module that compiles it.
PLAIN_SOURCES = {"plants.coulomb": "plants.joint1dof_laws"}


def _project_kernels():
    """Every numba dispatcher defined in the package's modules, found by importing them all."""
    found = {}
    for pkg in PACKAGES:
        top = importlib.import_module(pkg)
        names = [pkg] + [m.name for m in pkgutil.walk_packages(top.__path__, pkg + ".")]
        for name in names:
            if name.endswith(".__main__"):
                continue
            module = importlib.import_module(name)
            for obj in vars(module).values():
                if isinstance(obj, numba.core.dispatcher.Dispatcher):
                    found[(obj.py_func.__module__, obj.__name__)] = obj
    return found


def test_every_kernel_is_cached_on_disk_and_compiled_by_its_modules_warm_up():
    if not arm_physics.AVAILABLE:
        pytest.skip("numba disabled (PSMC_TUNER_NUMBA=0)")
    kernels = _project_kernels()
    modules = warm.kernel_modules()
    assert {"plants.arm_physics", "app.run.joint_servo_kernel"} <= set(modules)
    compiled_elsewhere = {m for m, _ in kernels if m in PLAIN_SOURCES}
    for m in compiled_elsewhere:  # its kernel is compiled (and warmed) by another module
        assert PLAIN_SOURCES[m] in modules and m not in modules
    assert {m for m, _ in kernels} - compiled_elsewhere <= set(modules), (
        "a module with kernels has no warm_up()")
    for (module, name), k in kernels.items():  # (inline="always": part of its callers' code)
        if k.targetoptions.get("inline") != "always":
            assert numba_cache._cache_file(k) is not None, f"{module}.{name} lacks cache=True"
    warm.warm_all(modules, say=lambda msg: None)
    assert all(warm.cold_kernels(importlib.import_module(m)) == [] for m in modules)


def test_after_warming_app_kernels_the_app_compiles_nothing_more(tmp_path):
    """serve warms APP_KERNELS, each module's warm_up() with every signature the web app's
    lanes call (else its first samples would still compile): in a fresh process, run the
    shipped arm presets in every mode, compare mode, a pole and the hand, and watch every
    kernel."""
    out = _run("""
        import importlib, pkgutil, numba
        from app.run import warm
        from app.io.presets import load_preset
        from app.sim import Simulation

        def signatures():
            found = {}
            for pkg in ("controllers", "plants", "app"):
                top = importlib.import_module(pkg)
                for m in pkgutil.walk_packages(top.__path__, pkg + "."):
                    if not m.name.endswith("__main__"):
                        for obj in vars(importlib.import_module(m.name)).values():
                            if isinstance(obj, numba.core.dispatcher.Dispatcher):
                                found[obj.py_func.__module__ + "." + obj.__name__] = [
                                    str(s) for s in obj.signatures]
            return found

        warm.warm_all(warm.APP_KERNELS, say=lambda msg: None)
        before = signatures()
        for name, mode in [("default", "joint_space"), ("exp4", "joint_space"),
                           ("arm-base-joint", "base_joint"), ("exp1-pole", "base_joint"),
                           ("default", "task_space")]:
            sim = Simulation(load_preset(name))
            sim.set_mode(mode)
            sim.set_compare(True)
            sim.hand_displacement = [0.0, 0.0, 0.01]
            sim.advance(0.02)
        after = signatures()
        print(len(after), sorted(k for k in after if after[k] != before[k]))
    """, tmp_path, ROOT)
    count, changed = out.split(" ", 1)
    assert int(count) >= 13
    assert changed.strip() == "[]", "compiled while the app ran: " + changed


def _env(*paths):
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env["PYTHONPATH"] = os.pathsep.join(map(str, paths))
    return env


def _run(code, cwd, *paths):
    out = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], cwd=cwd,
                         env=_env(*paths), capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    return out.stdout


def test_the_cache_of_the_installed_kernels_lies_next_to_their_sources_and_is_found_from_elsewhere(
        tmp_path):
    warm.warm_all(say=lambda msg: None)  # (normally loads what set-up or earlier tests compiled)
    out = _run("""
        import importlib
        from app.run import warm
        from plants import numba_cache
        for name in warm.kernel_modules():
            m = importlib.import_module(name)
            for k in numba_cache.kernels_of(m):
                print(m.__file__, numba_cache.cache_dir(k), numba_cache.is_cached(k))
    """, tmp_path, ROOT)
    rows = [line.split() for line in out.splitlines()]
    assert len(rows) >= 13
    for source, cache, cached in rows:
        assert Path(source).is_relative_to(ROOT), source
        assert Path(cache) == Path(source).parent / "__pycache__"
        assert cached == "True", (source, cache)


def _write_package(tmp_path, value):
    pkg = tmp_path / "pk"
    pkg.mkdir(exist_ok=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text(textwrap.dedent(f"""
        from numba import njit

        @njit(cache=True)
        def f(x):
            return x + {value}
    """))
    (pkg / "b.py").write_text(textwrap.dedent("""
        import sys
        from numba import njit
        from plants import numba_cache
        import pk.a
        from pk.a import f

        @njit(cache=True)
        def g(x):
            return 2.0 * f(x)

        numba_cache.depends_on(numba_cache.kernels_of(sys.modules[__name__]), pk.a)

        def warm_up():
            return g(1.0)
    """))


def test_a_change_in_a_file_whose_kernel_is_compiled_in_recompiles_the_caller(tmp_path):
    _write_package(tmp_path, "1.0")
    code = """
        import pk.b
        from app.run import warm
        print(warm.cold_kernels(pk.b), pk.b.g(1.0))
    """
    elsewhere = tmp_path / "cwd"
    elsewhere.mkdir()
    assert _run(code, elsewhere, tmp_path, ROOT).split() == ["['g']", "4.0"]
    assert _run(code, elsewhere, tmp_path, ROOT).split() == ["[]", "4.0"]  # loaded
    _write_package(tmp_path, "2.0")  # only a.py changes; numba alone would keep g = 4.0
    assert _run(code, elsewhere, tmp_path, ROOT).split() == ["['g']", "6.0"]
    assert (tmp_path / "pk" / "__pycache__").is_dir()


def test_warm_all_says_what_it_compiles_and_the_time_left_then_loads(tmp_path, monkeypatch):
    pkg = tmp_path / "slowk"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "kern.py").write_text(textwrap.dedent("""
        import time
        from numba import njit

        WARM_UP_COLD_S = 100.0

        @njit(cache=True)
        def k(x):
            return x * 3.0

        def warm_up():
            t0 = time.perf_counter()
            k(1.0)
            while time.perf_counter() - t0 < 0.5:  # a compile that takes a while, on the CPU
                pass
            return time.perf_counter() - t0
    """))
    monkeypatch.syspath_prepend(str(tmp_path))
    said = []
    seconds = warm.warm_all(["slowk.kern"], say=said.append, tick=0.1)
    assert said[0].startswith("compiling numba kernels: slowk.kern (1 of 1); about 100 s of CPU")
    assert any("s so far, compiling slowk.kern: about" in s and "s left" in s for s in said), said
    assert said[-1].startswith("numba kernels compiled in")
    assert seconds["slowk.kern"] >= 0.5
    out = _run("from app.run import warm; warm.warm_all(['slowk.kern']); "
               "warm.warm_all(['slowk.kern'], quiet=True)", tmp_path, tmp_path, ROOT)
    [line] = out.splitlines()  # the quiet second call says nothing
    assert line.startswith("psmc-tuner: numba kernels: all 1 loaded from the cache in ")
    assert line.endswith(f" s ({pkg / '__pycache__'})")


def test_serve_warms_the_kernels_before_it_builds_the_simulation(monkeypatch):
    calls = []

    class Stop(Exception):
        pass

    def fake_warm_all(*args, **kwargs):
        calls.append((args, kwargs))
        raise Stop

    monkeypatch.setattr(warm, "warm_all", fake_warm_all)
    monkeypatch.setattr(server_app, "Simulation", lambda *a, **k: pytest.fail("built first"))
    with pytest.raises(Stop):
        server_app.serve(rerun="off", block=False, port=0)  # 0: whatever else holds 8080
    assert calls == [((warm.APP_KERNELS,), {"quiet": True})]


def test_psmc_tuner_warm_from_another_directory_loads_what_the_tests_compiled(tmp_path):
    warm.warm_all(say=lambda msg: None)
    out = subprocess.run([sys.executable, "-m", "app", "warm"], capture_output=True, text=True,
                         timeout=300, cwd=tmp_path, env=_env(ROOT))
    assert out.returncode == 0, out.stderr
    assert "loaded from the cache" in out.stdout and "compiling" not in out.stdout, out.stdout


def test_warm_all_times_a_warm_up_that_returns_nothing(monkeypatch):
    """A kernel module's warm_up() need not return its seconds: warm_all times it itself
    (app.logs.fit_kernel's returned None, and on a cold cache `psmc-tuner warm` crashed on
    formatting it, leaving the kernels after it uncompiled)."""
    import sys
    import types

    calls = []
    fake = types.ModuleType("fake_cold_kernels")
    fake.warm_up = lambda: calls.append(1)  # returns None
    monkeypatch.setitem(sys.modules, "fake_cold_kernels", fake)
    monkeypatch.setattr(warm.numba_cache, "kernels_of", lambda m: [fake.warm_up])
    monkeypatch.setattr(warm, "cold_kernels", lambda m: ["k"])  # cold: the compiling path
    said = []
    seconds = warm.warm_all(["fake_cold_kernels"], say=said.append, tick=60.0)
    assert calls == [1] and seconds["fake_cold_kernels"] >= 0.0
    assert any("fake_cold_kernels: 0 s" in s for s in said), said


def test_a_light_modules_warm_up_leaves_none_of_its_kernels_cold(tmp_path):
    """On an empty cache (a fresh NUMBA_CACHE_DIR, in a fresh process), each kernel module that
    compiles in a few seconds warms every kernel it defines: one its ``warm_up`` forgets stays
    cold, and ``psmc-tuner warm`` would compile it again at every start (a test that calls it
    first, in-process, hides that; control_laws_jit's (40a) was such a kernel)."""
    import importlib

    light = [m for m in warm.kernel_modules()
             if getattr(importlib.import_module(m), "WARM_UP_COLD_S", 99.0) <= 3.0]
    assert "app.run.control_laws_jit" in light and "plants.joint1dof_laws" in light
    env = _env(ROOT)
    env["NUMBA_CACHE_DIR"] = str(tmp_path / "cache")
    code = ("import importlib; from app.run import warm\n"
            f"for name in {light!r}:\n"
            "    m = importlib.import_module(name); m.warm_up()\n"
            "    print(name, warm.cold_kernels(m))\n")
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env,
                         capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    lines = out.stdout.split("\n")
    assert [ln for ln in lines if ln and not ln.endswith(" []")] == [], out.stdout
    assert len([ln for ln in lines if ln]) == len(light)
