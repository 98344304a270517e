"""The paper's 1-DOF presets (Exp. I-III) on the web app's arm: base-joint mode.

The web app always simulates an arm. A ``joint1dof`` preset is translated to the arm's
``base_joint`` mode (every joint but the first held, Sec. V-A: "only the base joint was
used"), with the 1-DOF quantities along the end-effector's arc mapped to the joint by
the arc radius ``r`` (the tool's horizontal distance from the base axis at the home pose;
0.62 m on the UR5, 0.44 m on the paper's HP3J):

* gains: K, B, L, M scale by r², F by r (N -> N·m); H and J are times, unchanged;
* virtual object: m, b by r²; desired forces f_d by r;
* environment: the 1-DOF wall or rubber sheet becomes a :class:`plants.task_env.Pole`
  (linear law for the "almost rigid" aluminium pole, the rubber law of Fig. 4(b) for the
  sheet) beside the tool on the arc's negative side, touching at ``start_gap`` from the
  home tool point, as in Fig. 3;
* plant: the 1-DOF mass M_r, Coulomb and viscous friction map to the base joint's
  armature (so that link inertia + armature = M_r r²), F_c r and D r²;
* hand: the same spring-damper (task space, N/m); Exp. III's back-and-forth moves along
  the arc's tangent.

The other joints keep the arm's defaults (``plants/arm.py``); they are held anyway.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import warnings

import numpy as np

from app.io.preset_build import build_plant, place_at_start
from app.io.preset_fields import PresetError, VirtualObject
from app.io.preset_schema import Preset, preset_from_dict
from app.robust.uncertainty import translate_table
from controllers import GAIN_FIELDS, Gains

#: Contact distance from the pole's axis: pole radius + tool sphere radius [m].
POLE_RADIUS, TOOL_RADIUS = 0.02, 0.01


@functools.lru_cache(maxsize=8)
def _home(robot: str):
    arm = _default_arm(robot)
    link_inertia = float(arm.mass_matrix()[0, 0] - arm.armature[0])
    return (
        tuple(float(x) for x in arm.tool_position()),
        link_inertia,
        tuple(float(a) for a in arm.armature),
    )


def home_tool(robot: str) -> tuple[float, float, float]:
    """The tool point of ``robot`` at its home pose in base-joint mode [m]."""
    return _home(robot)[0]


def _arm_default(name: str, robot: str) -> tuple[float, ...]:
    return tuple(float(x) for x in getattr(_default_arm(robot), name))


@functools.lru_cache(maxsize=8)
def _default_arm(robot: str):
    from plants.arm import Arm, ArmParams

    return Arm(ArmParams(robot=robot, mode="base_joint"))


def arc_radius(robot: str) -> float:
    """Horizontal distance of the home tool point from the base joint's axis [m]."""
    x, y, _ = home_tool(robot)
    return math.hypot(x, y)


def to_arm_preset(preset: Preset, robot: str = "ur5") -> Preset:
    """``preset`` unchanged if it is an arm preset, else its base-joint translation."""
    if preset.plant.get("kind") == "arm":
        return preset
    x, y, z = home_tool(robot)
    r = math.hypot(x, y)
    g = preset.gains
    scale = {"K": r * r, "B": r * r, "L": r * r, "M": r * r, "H": 1.0, "J": 1.0, "F": r}

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        gains = Gains(
            **{
                n: np.asarray(getattr(g, n)) * scale[n]
                if np.ndim(getattr(g, n))
                else float(getattr(g, n)) * scale[n]
                for n in GAIN_FIELDS
            }
        )
    vo = preset.virtual_object
    virtual_object = VirtualObject(
        m=np.asarray(vo.m) * r * r if np.ndim(vo.m) else vo.m * r * r,
        b=np.asarray(vo.b) * r * r if np.ndim(vo.b) else vo.b * r * r,
        limits=vo.limits,
        v_max=None if vo.v_max is None else np.asarray(vo.v_max) / r,  # m/s on the arc -> rad/s
    )
    sc = preset.scenario
    tangent = (-y / r, x / r, 0.0)
    scenario = dataclasses.replace(
        sc, f_d=sc.f_d * r, f_d_switch=tuple(v * r for v in sc.f_d_switch), hand_axis=tangent
    )
    env = dict(preset.environment)
    kind = env.pop("kind", "none")
    if kind in ("wall", "rubber"):
        # contact point: start_gap along the arc on the negative side of the home tool
        phi0 = math.atan2(y, x)
        phi_c = phi0 - (sc.start_gap + POLE_RADIUS + TOOL_RADIUS) / r
        pole = {
            "kind": "pole",
            "center": [r * math.cos(phi_c), r * math.sin(phi_c)],
            "radius": POLE_RADIUS,
            "tool_radius": TOOL_RADIUS,
            "damping": float(env.get("damping", 50.0)),
        }
        if kind == "rubber":
            pole["law"] = "rubber"
        else:
            pole["stiffness"] = float(env.get("stiffness", 2e4))
        environment = pole
    else:
        environment = {"kind": "none"}
    plant = {"kind": "arm", "robot": robot, "mode": "base_joint"}
    _, link_inertia, armature = _home(robot)
    p1 = preset.plant
    if "mass" in p1:  # same inertia along the arc: M_r r² = link inertia + armature
        plant["armature"] = [max(0.0, float(p1["mass"]) * r * r - link_inertia), *armature[1:]]
    if "coulomb" in p1:
        plant["coulomb"] = [float(p1["coulomb"]) * r, *_arm_default("coulomb", robot)[1:]]
    if "viscous" in p1:
        plant["viscous"] = [float(p1["viscous"]) * r * r, *_arm_default("viscous", robot)[1:]]
    arm = dataclasses.replace(
        preset,
        name=preset.name,
        gains=gains,
        virtual_object=virtual_object,
        plant=plant,
        environment=environment,
        scenario=scenario,
        description=(preset.description + f" — on the arm's base joint (r = {r:.3f} m)").strip(
            " —"
        ),
    )

    arm = dataclasses.replace(arm, uncertainty=translate_table(preset, arm))
    try:
        return preset_from_dict(arm.to_dict(), source=preset.name)
    except PresetError:
        raise
    except (ValueError, TypeError) as exc:
        raise PresetError(f"{preset.name}: cannot run it on the arm: {exc}") from None


def to_1dof_preset(preset: Preset) -> Preset:
    """The 1-DOF robot that an arm preset's base joint is, seen along the arc: the inverse
    of :func:`to_arm_preset` (a ``joint1dof`` preset is returned unchanged).

    The arc radius ``r`` is the tool's horizontal distance from the base axis at the
    preset's start pose. Joint 1's gains and virtual object map back (K, B, L, M and m, b
    divided by r², F by r), the mass is the base joint's inertia there (link + armature) /
    r², the friction F_c / r and D / r²; a pole (linear law) becomes a wall of its
    stiffness and damping, a pole with the rubber law the rubber sheet of Fig. 4(b) with
    its damping, a plane wall a wall; f_d is divided by r. A circle of the hand has no
    1-DOF counterpart and is dropped. What the arm adds (the geometry of the pole, the
    other joints, held in base-joint mode anyway) is not represented.
    """
    if preset.plant.get("kind") != "arm":
        return preset

    arm = build_plant(dataclasses.replace(preset, plant={**preset.plant, "mode": "base_joint"}))
    place_at_start(preset, arm)
    x, y, _ = (float(c) for c in arm.tool_position())
    r = math.hypot(x, y)
    if not r > 1e-3:
        raise PresetError(f"{preset.name}: the tool is on the base axis (r = {r:g} m); "
                          "the base joint has no arc")
    inertia = float(arm.mass_matrix()[0, 0])

    def first(v) -> float:
        return float(np.ravel(v)[0])

    scale = {"K": r * r, "B": r * r, "L": r * r, "M": r * r, "H": 1.0, "J": 1.0, "F": r}

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        gains = Gains(**{n: first(getattr(preset.gains, n)) / scale[n] for n in GAIN_FIELDS})
    vo = preset.virtual_object
    virtual_object = VirtualObject(m=first(vo.m) / (r * r), b=first(vo.b) / (r * r))
    plant = {"kind": "joint1dof", "mass": inertia / (r * r), "radius": r,
             "coulomb": first(arm.coulomb) / r, "viscous": first(arm.viscous) / (r * r)}
    env = dict(preset.environment)
    kind = env.get("kind", "none")
    if kind == "pole" and env.get("law", "linear") == "rubber":
        environment = {"kind": "rubber", "damping": float(env.get("damping", 50.0))}
    elif kind in ("pole", "wall"):
        environment = {"kind": "wall", "stiffness": float(env.get("stiffness", 2e4)),
                       "damping": float(env.get("damping", 50.0))}
    else:
        environment = {"kind": "none"}
    sc = preset.scenario
    scenario = dataclasses.replace(
        sc, f_d=sc.f_d / r, f_d_switch=tuple(v / r for v in sc.f_d_switch),
        hand_motion="none" if sc.hand_motion == "circle" else sc.hand_motion)
    one = dataclasses.replace(
        preset, gains=gains, virtual_object=virtual_object, plant=plant,
        environment=environment, scenario=scenario,
        description=f"{preset.name}'s base joint as the 1-DOF robot (r = {r:.3f} m)")

    one = dataclasses.replace(one, uncertainty=translate_table(preset, one))
    try:
        return preset_from_dict(one.to_dict(), source=f"{preset.name} (base joint)")
    except PresetError:
        raise
    except (ValueError, TypeError) as exc:
        raise PresetError(f"{preset.name}: no 1-DOF counterpart: {exc}") from None
