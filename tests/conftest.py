"""Shared pytest set-up: hypothesis profiles, and the fixtures many modules use: a headless
``sim``; a TunerApp in process, ``tuner_app`` (a factory) and ``tuner`` (with websocket tabs,
:class:`app_util.Tuner`); the served app, ``served``; chromium, ``browser``.

Hypothesis: on CI (``CI`` set, as ``.ci/run`` runs) the examples are derandomized, so a run
is repeatable and a submission is judged by the same cases each time; locally they are
random, so developers keep exploring new ones (failures are kept in ``.hypothesis/``).
"""

from __future__ import annotations

import contextlib
import os
import sys
from pathlib import Path

import pytest
from hypothesis import settings

from app.server.app import TunerApp
from app.sim import Simulation

# The helper modules beside this file (browser_util, app_util, ...) are imported by their own
# names, ``from browser_util import ...``: pytest's default import mode puts this folder on
# sys.path; this line does it under ``--import-mode=importlib`` too.
if str(Path(__file__).resolve().parent) not in sys.path:
    sys.path.insert(0, str(Path(__file__).resolve().parent))

from app_util import Tuner  # noqa: E402
from browser_util import free_port, launch_chromium, served_app  # noqa: E402

settings.register_profile("ci", derandomize=True, database=None, print_blob=True)
settings.register_profile("dev", print_blob=True)
settings.load_profile("ci" if os.environ.get("CI") else "dev")


# ------------------------------------------------------------------ the served app, its tab

@contextlib.contextmanager
def _tuner_app(preset=None, running: bool = False, start_thread: bool = True):
    """A :class:`app.server.app.TunerApp` on a fresh viser server on a free port (rerun
    off) around a new ``Simulation(preset)``; ``running``: its clock thread started and
    playing. Closed, stopped and its server stopped on exit."""
    import viser

    server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    sim = Simulation(preset)
    app = TunerApp(server, sim, start_thread=start_thread)
    if running:
        sim.start()
        sim.play()
    try:
        yield app
    finally:
        app.close()
        sim.stop()
        server.stop()


@pytest.fixture(scope="session")
def tuner_app():
    """``with tuner_app(preset=None, running=False, start_thread=True) as app:`` a TunerApp
    in process, driven through its handles (a module's ``app`` or ``tuner`` fixture)."""
    return _tuner_app


@pytest.fixture(scope="module")
def browser():
    """Debian chromium through playwright, one per test module."""
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        b = launch_chromium(pw)
        yield b
        b.close()


@pytest.fixture(scope="module")
def served():
    """``serve(..., block=False)`` with the default preset (the code path of ``psmc-tuner
    serve --rerun off``), in process so a test can read the simulation; a module that needs
    another preset or a paused start defines its own ``served``."""
    with served_app() as app:
        yield app


@pytest.fixture
def sim():
    """A headless ``Simulation`` of the default preset (UR5, joint space, PSMC2+AFF), stepped by
    the test (``advance``); a module may define its own ``sim``."""
    s = Simulation()
    yield s
    s.stop()


@pytest.fixture
def tuner():
    """A :class:`app_util.Tuner`: a TunerApp with its display thread on a free port, rerun off,
    and the websocket tabs the test opens (``tuner.client()``); a module may define its own."""
    t = Tuner()
    yield t
    t.close()
