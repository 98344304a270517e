"""What the parts of :class:`app.sim.Simulation` share: its state and core, declared once.

``Simulation`` is one object whose methods are grouped by concept in files: live editing
(:mod:`app.sim.editing`), mode translation (:mod:`app.sim.modes`), snapshots
(:mod:`app.sim.snapshot`), and the lanes, stepping and reset (:mod:`app.sim.simulation`). The
grouped parts are not objects of their own: they have no lifetime, thread or state apart from
the simulation, so they are written as classes that ``Simulation`` inherits. The one part that
does have its own (a thread, its events, its timing figures) is a separate object that the
simulation owns: its :class:`app.sim.clock.Clock`.

So that no part reads state that is set somewhere out of sight, every part derives from
:class:`SimulationState`, which declares (as annotations, no values) each attribute and core
method the parts use, and what it means. ``tests/test_sim_parts.py`` fails when a part uses a
``self.`` name that is neither its own nor declared here, or when a name declared here is
not provided by ``Simulation``.
"""

from __future__ import annotations

import queue
import threading
from typing import TYPE_CHECKING, Callable, Sequence

import numpy as np

if TYPE_CHECKING:  # types only: the parts must not import the simulation module
    from app.io.presets import Preset, Scenario, VirtualObject
    from app.sim.clock import Clock, SimEvent
    from app.sim.lanes import SimLane
    from controllers import Gains


class SimulationState:
    """The state and core methods of :class:`app.sim.Simulation` that its parts use.

    Set in ``Simulation.__init__`` and ``Simulation.apply_preset`` (under the lock).
    """

    #: Guards the lanes and every parameter below; the clock holds it around each block.
    _lock: threading.RLock
    #: The lanes stepped together (one per scheme compared), rebuilt by :attr:`_rebuild`.
    lanes: list[SimLane]
    #: The preset in force (what :meth:`to_preset` writes), and the one last loaded.
    preset: Preset
    loaded_preset: Preset
    #: The live parameters: servo gains, virtual object and scenario of the preset in force.
    gains: Gains
    virtual_object: VirtualObject
    scenario: Scenario
    #: The scheme of the single lane, whether three schemes run side by side, and which.
    variant: str
    compare: bool
    compare_variants: tuple[str, ...]
    #: Per-gain joint profiles kept across rescaling (name -> per-joint factors).
    _profiles: dict[str, np.ndarray]
    #: The hand handle's displacement [m], or None when nobody holds it.
    _hand_displacement: np.ndarray | None
    #: Messages for the user (divergence, end of scenario, notices).
    events: queue.Queue[SimEvent]
    #: Simulated time [s] of the lanes, and the real-time clock that paces them.
    t: float
    clock: Clock
    #: The clock's figures, as the simulation exposes them.
    playing: bool
    realtime_factor: float
    capacity: float
    missed_steps: int
    #: The sample time [s], the servo's coordinates and the mode of the preset in force.
    dt: float
    dof: int
    mode: str
    #: Load ``preset`` as the new state (lanes rebuilt, history cleared).
    apply_preset: Callable[..., None]
    #: Rebuild the lanes from ``preset`` (default: the one in force) with ``variants``.
    _rebuild: Callable[[Preset | None, Sequence[str] | None], None]
    #: Reset time, lanes and history to the start (called with the lock held).
    _reset_locked: Callable[[], None]
