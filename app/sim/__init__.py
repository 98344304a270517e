"""The web app's simulation, headless: lanes stepped together, live parameters, a clock.

No viser here (``app/server/`` draws it and serves the panel). By concept:

- :mod:`app.sim.simulation`: :class:`Simulation`, its lanes (building, installing, stepping,
  reset) and the hand handle; it is composed of the parts below and owns a :class:`Clock`.
- :mod:`app.sim.lanes`: :class:`SimConfig`, :class:`SimLane`, the default preset and lane
  factory, a scenario's scripted hand motion.
- :mod:`app.sim.editing`: live parameter editing (gains, scheme, virtual object, hand,
  environment, ground, scenario).
- :mod:`app.sim.modes`: mode translation (joint space, base joint, task space).
- :mod:`app.sim.snapshot`: what the scene and plots read, and ``to_preset``.
- :mod:`app.sim.state`: :class:`SimulationState`, the state the parts above share, declared.
- :mod:`app.sim.clock`: the real-time :class:`Clock`, :class:`SimEvent`, :class:`SimInputError`.
- :mod:`app.sim.history`: the per-lane ring buffer the plots read (:class:`History`).

>>> from app.sim import Simulation
"""

from app.io.presets import Scenario
from app.sim.clock import RUNAWAY_POSITION, Clock, SimEvent, SimInputError
from app.sim.history import History
from app.sim.lanes import DEFAULT_COMPARE, ENV_KINDS, MODES, SimConfig, SimLane, default_preset
from app.sim.simulation import Simulation

__all__ = [
    "DEFAULT_COMPARE",
    "ENV_KINDS",
    "MODES",
    "RUNAWAY_POSITION",
    "Clock",
    "History",
    "SimConfig",
    "SimEvent",
    "SimInputError",
    "SimLane",
    "Simulation",
    "Scenario",
    "default_preset",
]
