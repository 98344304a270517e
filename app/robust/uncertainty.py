"""Plant uncertainty: the box of ranges, its samples, and a sample applied to a preset.

The box is the preset's ``[uncertainty]`` table (validated by
:func:`app.io.presets.check_uncertainty`), with ``--vary NAME:LO:HI`` entries added or
replacing the preset's. On the 1-DOF robot a value is the parameter itself (absolute SI:
``mass`` kg, ``coulomb`` N, ``viscous`` N·s/m, ``stiffness`` N/m of a wall,
``noise_std`` N, ``delay`` samples of the force sensor, each sample's value rounded to
the nearest whole sample), but ``rubber_factor`` (a factor on the rubber's φ, 1 = Fig. 4(b)'s fit)
and ``hand_period`` / ``hand_amplitude`` (scales on the scripted hand's period and
amplitude). On an arm every value is a scale on the preset's per-joint values
(``coulomb``, ``viscous``, ``rotor_inertia``; 1 = the preset), and ``hand_period`` /
``hand_amplitude`` likewise, but ``payload``: the absolute mass at the tool [kg]
(:attr:`plants.arm.ArmParams.payload`, a point mass whose weight the gravity compensation
does not know).

**Samples** (:func:`make_samples`): the nominal plant first, then the box's 2^d corners,
then a seeded Latin hypercube (:class:`scipy.stats.qmc.LatinHypercube`) filling up to
``--samples N``; or, with ``--grid``, the nominal and the full grid of ``k`` values per
parameter (``k = floor(N^(1/d))``, at least 2, so the corners are in it).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from app.io.preset_build import build_plant
from app.io.preset_fields import PresetError
from app.io.preset_schema import Preset
from app.io.preset_uncertainty import check_uncertainty, uncertainty_names
from app.io.spec_text import parse_bounds, split_spec
from controllers.errors import PsmcError
from plants.contact import RubberSheet, Wall
from plants.joint1dof import Joint1DOFParams
from plants.sensor import SensorParams

MAX_SAMPLES = 4096
MAX_CORNER_DIMS = 10


class UncertaintyError(PsmcError, ValueError):
    """A bad ``--vary`` / ``--samples`` / box: one line for the user."""


def parse_vary(text: str, preset: Preset) -> tuple[str, tuple[float, float]]:
    """``NAME:LO:HI`` -> ``(name, (lo, hi))``, checked as a ``[uncertainty]`` entry."""
    names = ", ".join(applicable(preset))
    name, lo_s, hi_s = split_spec(text, 3, f"--vary {text!r} must be NAME:LO:HI, e.g. mass:6:10; "
                                  f"names for this preset: {names}", UncertaintyError)
    lo, hi = parse_bounds(f"--vary {name}", lo_s, hi_s, UncertaintyError, ("LO", "HI"))
    try:
        (entry,) = check_uncertainty({name: [lo, hi]}, preset.plant, preset.environment,
                                     preset.scenario, "--vary ").items()
    except PresetError as exc:
        raise UncertaintyError(str(exc)) from None
    return entry


def applicable(preset: Preset) -> dict:
    """Names that apply to ``preset`` -> (what, unit, low, strict)."""
    return uncertainty_names(preset.plant, preset.environment, preset.scenario)


def unit(preset: Preset, name: str) -> str:
    return applicable(preset)[name][1]


def make_box(preset: Preset, vary=()) -> dict[str, tuple[float, float]]:
    """The preset's ``[uncertainty]`` with the ``--vary`` texts applied (later wins)."""
    box = dict(preset.uncertainty)
    for text in vary:
        name, rng = parse_vary(text, preset)
        box[name] = rng
    if not box:
        raise UncertaintyError("nothing varies: give --vary NAME:LO:HI or an [uncertainty] "
                               f"table; names for this preset: {', '.join(applicable(preset))}")
    return box


def nominal(preset: Preset, name: str) -> float:
    """Where the preset itself sits for ``name`` (1 for a scale)."""
    if name == "payload":
        return float(preset.plant.get("payload", 0.0))
    if name == "delay":
        return float(preset.sensor.get("delay", 0))
    if preset.plant.get("kind") == "arm" or name in ("rubber_factor", "hand_period",
                                                       "hand_amplitude"):
        return 1.0

    if name in ("mass", "coulomb", "viscous"):
        return float(preset.plant.get(name, getattr(Joint1DOFParams, name)))
    if name == "noise_std":
        return float(preset.sensor.get("noise_std", SensorParams.noise_std))
    if name == "stiffness":
        return float(preset.environment.get("stiffness", Wall.stiffness))
    raise UncertaintyError(f"no nominal value for {name!r}")


@dataclasses.dataclass(frozen=True)
class Samples:
    """``values`` (N, d) over ``names``; ``kinds[i]`` is nominal, corner, lhs or grid."""

    names: tuple[str, ...]
    values: np.ndarray
    kinds: tuple[str, ...]
    method: str
    seed: int

    def __len__(self) -> int:
        return len(self.kinds)

    def sample(self, i: int) -> dict[str, float]:
        return {n: float(v) for n, v in zip(self.names, self.values[i])}


def make_samples(preset: Preset, box: dict, n: int, seed: int = 0,
                 grid: bool = False, fresh: bool = False) -> Samples:
    """The nominal, the corners and a Latin hypercube (or a grid); see the module doc.
    ``fresh``: the Latin hypercube alone (held-out samples)."""
    if isinstance(n, bool) or int(n) != n or not 1 <= n <= MAX_SAMPLES:
        raise UncertaintyError(f"--samples {n!r} is out of range; allowed 1..{MAX_SAMPLES}")
    n = int(n)
    names = tuple(box)
    d = len(names)
    lo = np.array([box[k][0] for k in names], float)
    hi = np.array([box[k][1] for k in names], float)
    if fresh:
        from scipy.stats import qmc

        u = qmc.LatinHypercube(d=d, seed=np.random.default_rng(seed)).random(n)
        return Samples(names, _whole(names, lo + u * (hi - lo)), ("lhs",) * n, "lhs",
                       int(seed))
    nom = np.array([nominal(preset, k) for k in names], float)
    if grid:
        k = max(2, int(math.floor(n ** (1.0 / d) + 1e-9)))
        axes = [np.linspace(a, b, k) for a, b in zip(lo, hi)]
        mesh = np.stack([m.ravel() for m in np.meshgrid(*axes, indexing="ij")], axis=1)
        values = _whole(names, np.vstack([nom[None, :], mesh]))
        kinds = ("nominal",) + ("grid",) * len(mesh)
        return Samples(names, values, kinds, "grid", int(seed))
    if d > MAX_CORNER_DIMS:
        raise UncertaintyError(f"{d} parameters vary: at most {MAX_CORNER_DIMS} (the box's "
                               "corners are always run)")
    corners = np.array([[hi[j] if (c >> j) & 1 else lo[j] for j in range(d)]
                        for c in range(2 ** d)], float)
    fixed = 1 + len(corners)
    if n < fixed:
        raise UncertaintyError(f"--samples {n} is fewer than the nominal plus the box's "
                               f"{len(corners)} corners; use --samples {fixed} or more")
    values = [nom[None, :], corners]
    kinds = ["nominal"] + ["corner"] * len(corners)
    if n > fixed:
        from scipy.stats import qmc

        u = qmc.LatinHypercube(d=d, seed=np.random.default_rng(seed)).random(n - fixed)
        values.append(lo + u * (hi - lo))
        kinds += ["lhs"] * (n - fixed)
    return Samples(names, _whole(names, np.vstack(values)), tuple(kinds), "lhs", int(seed))


def _whole(names: tuple, values: np.ndarray) -> np.ndarray:
    """The ``delay`` column rounded to whole samples (what :func:`apply` sets)."""
    if "delay" in names:
        j = names.index("delay")
        values[:, j] = np.floor(values[:, j] + 0.5)
    return values


def apply(preset: Preset, values: dict[str, float]) -> Preset:
    """``preset`` with one sample's values set; validated by the classes that hold them."""
    plant = dict(preset.plant)
    env = dict(preset.environment)
    sensor = dict(preset.sensor)
    sc = {}
    arm = plant.get("kind") == "arm"
    resolved = None
    for name, value in values.items():
        value = float(value)
        if name == "hand_period":
            sc["hand_frequency"] = preset.scenario.hand_frequency / value
        elif name == "hand_amplitude":
            sc["hand_amplitude"] = preset.scenario.hand_amplitude * value
        elif name == "payload":
            plant["payload"] = value
        elif name == "delay":
            sensor["delay"] = int(math.floor(value + 0.5))
        elif arm:
            if name == "rotor_inertia" and plant.get("armature") is not None:
                key = "armature"
            else:
                key = name
            base = plant.get(key)
            if base is None:
                if resolved is None:
                    resolved = _arm_values(preset)
                base = resolved[key]
            plant[key] = [float(x) * value for x in np.broadcast_to(
                np.asarray(base, float), (preset.dof,))]
        elif name in ("mass", "coulomb", "viscous"):
            plant[name] = value
        elif name == "stiffness":
            env["stiffness"] = value
        elif name == "rubber_factor":
            base = RubberSheet(**{k: v for k, v in env.items() if k in ("c1", "c3")})
            env["c1"], env["c3"] = base.c1 * value, base.c3 * value
        elif name == "noise_std":
            sensor["noise_std"] = value
        else:
            raise UncertaintyError(f"{name!r} cannot be applied to this preset")
    scenario = dataclasses.replace(preset.scenario, **sc) if sc else preset.scenario
    try:
        return preset.replace(plant=plant, environment=env, sensor=sensor, scenario=scenario)
    except PresetError as exc:
        raise UncertaintyError(str(exc)) from None


def _arm_values(preset: Preset) -> dict:
    """The arm's resolved per-joint coulomb, viscous and rotor inertia (defaults filled)."""
    arm = build_plant(preset)
    ratio = float(preset.plant.get("gear_ratio", 100.0))
    return {"coulomb": arm.coulomb.copy(), "viscous": arm.viscous.copy(),
            "rotor_inertia": arm.armature / ratio ** 2}


def translate_table(src: Preset, dst: Preset) -> dict:
    """``src``'s ``[uncertainty]`` for ``dst``, its translation between the 1-DOF robot and
    the arm's base joint (:mod:`app.io.base_joint`): friction ranges change between
    absolute values (1-DOF) and scales (arm) about each side's own nominal, the hand's
    scales stay; what the other side has no name for (the 1-DOF mass, the environment, the
    sensor; the arm's armature and payload) is left out."""
    out = {}
    valid = applicable(dst)
    src_arm = src.plant.get("kind") == "arm"
    for name, (lo, hi) in src.uncertainty.items():
        if name not in valid:
            continue
        if name in ("coulomb", "viscous"):
            if src_arm:  # scale -> absolute about the 1-DOF nominal
                n = nominal(dst, name)
                out[name] = (lo * n, hi * n)
            else:  # absolute -> scale about the 1-DOF nominal
                n = nominal(src, name)
                if not n > 0:
                    continue
                out[name] = (lo / n, hi / n)
        elif name in ("hand_period", "hand_amplitude"):
            out[name] = (lo, hi)
    return out
