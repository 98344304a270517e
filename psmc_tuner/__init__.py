"""psmc-tuner's public Python API: script a run from one import.

>>> from psmc_tuner import load_preset, build_lanes, run
>>> preset = load_preset("exp1-pole")
>>> traces = run(build_lanes(preset, ["psmc2+aff"]), duration=0.1, dt=preset.dt)

- Presets: :func:`load_preset` (a shipped name or a TOML path), :func:`parse_preset`,
  :func:`list_presets`, :func:`for_robot` (fit a preset to a robot), :class:`Preset`.
- Closed loops: :func:`build_lanes` (one :class:`Lane` per servo scheme, each with its own
  plant) and :func:`run` (step them together, returns one :class:`Trace` per lane).
- The web app's simulation without the web: :class:`Simulation` (``advance(seconds)``,
  ``hand_displacement``, ``set_mode``, ``snapshot()``).
- Stability maps: :func:`parse_axis` and :func:`compute_map`.
- The control laws, as in :mod:`controllers`: :class:`Gains`, :func:`make_controller`,
  :data:`VARIANTS`, :class:`Admittance`, :class:`CartesianAdmittance`.
- Errors: every error meant for a user derives from :class:`PsmcError`.

Everything else under ``app/`` is internal and may move.
"""

from __future__ import annotations

import controllers
from app.io.presets import (
    Preset,
    PresetError,
    build_lanes,
    for_robot,
    list_presets,
    load_preset,
    parse_preset,
)
from app.map.axes import Axis, AxisError, parse_axis
from app.map.compute import MapResult, compute_map
from app.run.loop import DivergedError, Lane, Trace, run
from app.sim import SimConfig, SimInputError, Simulation
from controllers import (
    VARIANTS,
    Admittance,
    CartesianAdmittance,
    GainError,
    Gains,
    PsmcError,
    make_controller,
)

__all__ = [
    "VARIANTS",
    "Admittance",
    "Axis",
    "AxisError",
    "CartesianAdmittance",
    "DivergedError",
    "GainError",
    "Gains",
    "Lane",
    "MapResult",
    "Preset",
    "PresetError",
    "PsmcError",
    "SimConfig",
    "SimInputError",
    "Simulation",
    "Trace",
    "build_lanes",
    "compute_map",
    "controllers",
    "for_robot",
    "list_presets",
    "load_preset",
    "make_controller",
    "parse_axis",
    "parse_preset",
    "run",
]
