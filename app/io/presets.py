"""TOML presets: load, validate, export, and build the closed loop they describe.

A preset is one TOML file with these tables (all optional except ``[controller]``)::

    name = "exp1-rubber"            # free text
    description = "..."
    dt = 0.001                      # sample time T [s], shared by servo, admittance, plant

    [controller]                    # variant and the gains of (36) / (7)
    variant = "psmc2+aff"           # one of controllers.VARIANTS
    compare = ["psmc2+aff", "psmc+aff", "spid+aff"]   # lanes for side-by-side runs
    retune = "paper"                # live gain change: "paper" (τ jumps) | "bumpless"
    K = 60000.0                     # scalar, or one value per joint: [30000.0, 100000.0, ...]
    B = 1000.0 ; L = 90000.0 ; M = 10.0 ; H = 0.4 ; J = 0.04 ; F = 20.0

    [virtual_object]                # admittance (6)/(40): m [kg], b [N·s/m] (per joint allowed)
    m = 1.0
    b = 1.0
    limits = "urdf"                 # arm: virtual object kept inside the URDF limits | "none"
    space = "joint"                 # arm: "joint" (one object per joint) | "task" (the tool pose)
    m_t = 40.0 ; b_t = 200.0        # task space: mass [kg], damping [N·s/m] (1 or 3 numbers)
    m_r = 0.4 ; b_r = 2.0           # task space: inertia [kg·m²], damping [N·m·s/rad]
    grasp_offset = [0.0, 0.0, 0.0]  # task space: where the hand acts, from the tool point [m]
    v_max = 1.0                     # arm: its speed limit [rad/s] instead of the URDF's (optional)

    [plant]                         # kind = "joint1dof" | "arm"; other keys: the plant's parameters
    [environment]                   # kind: none | wall | rubber (1-DOF), none | wall | pole (arm)
    [hand]                          # spring-damper hand: stiffness, damping, max_force
    [sensor]                        # force sensor: noise_std, cutoff_hz, order, seed, delay
    [scenario]                      # kind, duration, f_d schedule, scripted hand, start state
    [uncertainty]                   # name = [lo, hi]: the plant's ranges (robust, tune)

The keys of ``[plant]``, ``[environment]``, ``[hand]`` and ``[sensor]`` are exactly the
constructor parameters of the classes in ``plants/`` (``psmc-tuner preset schema`` prints
them), so the preset loader can never drift from the code. Every value is validated: an
unknown key is an error naming it and the nearest valid key; a wrong type or an
out-of-range value names the field and the allowed range.

This module is the presets' front: it re-exports the public names of the modules that hold
them, one concept each, each importing only (some of) the ones listed before it:

* :mod:`app.io.preset_fields`: :class:`PresetError`, ``[scenario]`` and ``[virtual_object]``
  (:class:`Scenario`, :class:`VirtualObject`), the registries of ``plants/`` classes, and
  the coercion of a table's values;
* :mod:`app.io.preset_uncertainty`: the ``[uncertainty]`` names and their check;
* :mod:`app.io.preset_bounds`: :data:`PRESET_BOUNDS` and the file-wide limits;
* :mod:`app.io.preset_schema`: the :class:`Preset`, its validation from plain data, TOML
  text in and out, and :func:`schema_text`;
* :mod:`app.io.preset_build`: the plant, environment and lanes a preset describes;
* :mod:`app.io.preset_files`: shipped presets by name and files by path (through
  :mod:`app.io.export` for JSON and YAML);
* :mod:`app.io.preset_robot`: :func:`for_robot` (which calls :mod:`app.io.base_joint`; that
  module imports the ones above, never this front).
"""

from __future__ import annotations

from app.io.preset_bounds import (
    DT_RANGE,
    INFINITE_OK,
    MAX_ARRAY,
    MAX_MAGNITUDE,
    MAX_NESTING,
    PRESET_BOUNDS,
)
from app.io.preset_build import (
    build_environment,
    build_lanes,
    build_plant,
    hand_motion,
    place_at_start,
    scenario_driver,
    start_position,
)
from app.io.preset_fields import (
    ENV_KINDS,
    HAND_CLASS,
    HAND_MOTIONS,
    MAX_PRESET_BYTES,
    PLANT_KINDS,
    SCENARIO_KINDS,
    SENSOR_CLASS,
    VO_LIMITS,
    VO_SPACES,
    PresetError,
    Scenario,
    VirtualObject,
)
from app.io.preset_files import list_presets, load_preset, load_shipped_preset
from app.io.preset_robot import ROBOT_SPECIFIC_PLANT_KEYS, for_robot
from app.io.preset_schema import (
    SECTIONS,
    TOP_KEYS,
    Preset,
    parse_preset,
    preset_from_dict,
    preset_to_toml,
    schema_text,
    tomllib,
)
from app.io.preset_uncertainty import (
    UNCERTAINTY_1DOF,
    UNCERTAINTY_ARM,
    UNCERTAINTY_NAMES,
    check_uncertainty,
    uncertainty_names,
)
from presets import PRESET_DIR

__all__ = [
    "DT_RANGE", "ENV_KINDS", "HAND_CLASS", "HAND_MOTIONS", "INFINITE_OK", "MAX_ARRAY",
    "MAX_MAGNITUDE", "MAX_NESTING", "MAX_PRESET_BYTES", "PLANT_KINDS", "PRESET_BOUNDS",
    "PRESET_DIR", "ROBOT_SPECIFIC_PLANT_KEYS", "SCENARIO_KINDS", "SECTIONS", "SENSOR_CLASS",
    "TOP_KEYS", "UNCERTAINTY_1DOF", "UNCERTAINTY_ARM", "UNCERTAINTY_NAMES", "VO_LIMITS",
    "VO_SPACES", "Preset", "PresetError", "Scenario", "VirtualObject", "build_environment",
    "build_lanes", "build_plant", "check_uncertainty", "for_robot", "hand_motion",
    "list_presets", "load_preset", "load_shipped_preset", "parse_preset", "place_at_start",
    "preset_from_dict", "preset_to_toml", "scenario_driver", "schema_text", "start_position",
    "tomllib", "uncertainty_names",
]
