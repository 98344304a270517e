"""Loading the robots that :class:`plants.arm.Arm` simulates (pinocchio models).

``robot`` (``ArmParams.robot``, ``[plant] robot``, ``--robot``) is one of:

* an **example-robot-data name** (``ur5``, ``ur10``, ``panda``, ...);
* a **URDF file** (``*.urdf``, or any XML file whose root is ``<robot>``);
* an **MJCF file** (``*.xml`` / ``*.mjcf`` whose root is ``<mujoco>``), read by pinocchio's
  ``buildModelFromMJCF`` / ``buildGeomFromMJCF``.

A file must describe a fixed-base arm with 1 to 7 revolute, continuous or prismatic
joints; a floating base (URDF ``floating`` / ``planar`` joints, MJCF ``freejoint``), ball
joints and closed chains (a link with two parents, MJCF ``<equality>`` constraints) are
refused with one line (:class:`RobotError`).

**Mesh search** (URDF): a mesh ``package://PKG/REST`` is looked for as ``D/PKG/REST`` and,
when D's own name is PKG, ``D/REST``; a relative mesh path ``REST`` (and ``file://``) as
``D/REST``; D runs over the URDF file's folder, then each of its parents up to the root,
then each ``--package-path`` directory (:func:`set_package_paths`), in that order; the
first file that exists wins. A visual whose mesh is not found is dropped, and the links
that lost a mesh are drawn as capsules (radius :data:`CAPSULE_RADIUS`) from their joint's
origin to each child joint's origin (and to the tool frame).

**Defaults** for what a file does not give, each said once at load
(:attr:`RobotInfo.notes`, printed by ``serve`` and shown in the app's panel):

* position limits: a URDF ``revolute`` joint without ``lower``/``upper`` (or with
  lower >= upper) gets ±π rad, a ``prismatic`` one ±0.5 m; a ``continuous`` joint (and an
  MJCF joint without ``range``, MuJoCo's unlimited joint) is unbounded;
* efforts: :data:`DEFAULT_EFFORT` (100 N·m or N) where missing or 0 (not used by the
  simulation, whose bound is the servo's F);
* velocities: :data:`DEFAULT_VELOCITY` (π rad/s, 1 m/s for prismatic) where missing or
  0; the virtual object's speed limit when a preset gives no ``v_max``;
* the tool frame: the last link (the model's last body frame), or ``--tool-frame`` /
  ``[plant] tool_frame``;
* the start configuration ``q0``: zero (the middle of the limits where zero is outside
  them), or ``[plant] q0``;
* Coulomb friction, viscous friction and armature: the file's (URDF ``<dynamics friction
  damping>``, MJCF ``frictionloss``, ``damping``, ``armature``), zero unless given, or
  ``[plant] coulomb`` / ``viscous`` / ``armature``.
"""

from __future__ import annotations

import contextlib
import contextvars
import dataclasses
import functools
import math
import os
import re
import tempfile
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pinocchio as pin

from controllers.errors import PsmcError

#: Joint counts accepted from a file.
MAX_JOINTS = 7
#: Default effort limit [N·m or N] where the file gives none.
DEFAULT_EFFORT = 100.0
#: Default velocity limit [rad/s] (revolute) and [m/s] (prismatic) where the file gives none.
DEFAULT_VELOCITY = {"revolute": math.pi, "prismatic": 1.0}
#: Default position limits of a URDF joint without them: ±π rad, ±0.5 m.
DEFAULT_RANGE = {"revolute": math.pi, "prismatic": 0.5}
#: Radius of the capsules drawn for links whose meshes are missing [m].
CAPSULE_RADIUS = 0.03
#: Suffixes read as robot files (anything else that names an existing file is one too).
FILE_SUFFIXES = (".urdf", ".xml", ".mjcf")

#: ``--package-path`` directories, searched after the URDF's folder and its parents.
PACKAGE_PATHS: list[Path] = []

#: Default configurations [rad] (tool in front of the robot, wrist down, far from
#: singularities). Robots not listed use the robot's reference ``q0``.
DEFAULT_Q0 = {
    "ur5": (0.0, -1.2, 1.6, -1.97, -1.57, 0.0),
    "ur10": (0.0, -1.2, 1.6, -1.97, -1.57, 0.0),
    "ur3": (0.0, -1.2, 1.6, -1.97, -1.57, 0.0),
}
#: Tool frame by robot; otherwise the last frame of the (reduced) model.
TOOL_FRAMES = {"ur5": "tool0", "ur10": "tool0", "ur3": "tool0", "panda": "panda_hand_tcp"}
#: Joints held in place by :func:`load_robot` (the panda's fingers).
LOCKED_JOINTS = {"panda": ("panda_finger_joint1", "panda_finger_joint2")}


class ArmParamError(PsmcError, ValueError):
    """An arm parameter is out of its allowed range (the message names the field)."""


class RobotError(ArmParamError):
    """A robot cannot be loaded, or is not a fixed-base arm of 1-7 joints (one line)."""


@dataclasses.dataclass(frozen=True)
class RobotInfo:
    """What :func:`load_robot` found besides the model.

    Attributes:
        name: the ``robot`` string as given.
        source: ``"example-robot-data"``, ``"urdf"`` or ``"mjcf"``.
        path: the file (absolute), or None for a name.
        notes: the defaults applied and the meshes not found, one sentence each.
        tool_frame: the default tool frame of a file (the last link), or None (a name:
            :data:`TOOL_FRAMES` or the model's last frame).
        capsules: links drawn as capsules because their meshes were not found.
    """

    name: str
    source: str
    path: str | None
    notes: tuple[str, ...]
    tool_frame: str | None = None
    capsules: tuple[str, ...] = ()

    @property
    def is_file(self) -> bool:
        return self.path is not None


def set_package_paths(dirs) -> None:
    """The ``--package-path`` directories (searched in order after the URDF's folders).

    Raises :class:`RobotError` when one is not a directory.
    """
    paths = []
    for d in dirs or ():
        p = Path(d).expanduser()
        if not p.is_dir():
            raise RobotError(f"--package-path {d}: not a directory")
        paths.append(p.resolve())
    PACKAGE_PATHS[:] = paths


def is_robot_file(name) -> bool:
    """True when ``name`` is meant as a robot file (a URDF / MJCF suffix, a path separator,
    or an existing file), False for an example-robot-data name."""
    if not isinstance(name, str) or not name:
        return False
    return (
        name.lower().endswith(FILE_SUFFIXES)
        or "/" in name
        or os.sep in name
        or Path(name).is_file()
    )


def load_robot(name: str):
    """Load ``name`` (an example-robot-data name, a URDF or an MJCF file); return
    ``(model, visual_model, q_ref)``.

    Joints of :data:`LOCKED_JOINTS` are removed with ``pinocchio.buildReducedModel`` at
    the robot's reference configuration (the panda's fingers are locked this way).
    Parsing is cached; every call returns fresh copies, so arms never share a model.

    Raises:
        RobotError (an :class:`ArmParamError`): the robot is unknown, its file does not
        parse, or it is not a fixed-base arm with 1-7 one-DOF joints.
    """
    model, visual, q_ref, _ = _load_cached(*_cache_key(name))
    return pin.Model(model), visual.copy(), q_ref.copy()


def robot_info(name: str) -> RobotInfo:
    """The :class:`RobotInfo` of ``name`` (loads it, cached)."""
    return _load_cached(*_cache_key(name))[3]


def robot_notes(name: str) -> tuple[str, tuple[str, ...]]:
    """``(label, notes)`` for a panel: a file's name and its :attr:`RobotInfo.notes`, or
    an example-robot-data name and no notes."""
    if not is_robot_file(name):
        return name, ()
    try:
        info = robot_info(name)
    except RobotError as exc:
        return Path(name).name, (str(exc),)
    return f"{Path(name).name} ({info.source.upper()})", info.notes


def default_tool_frame(name: str, model) -> str:
    """The tool frame used when none is given: :data:`TOOL_FRAMES`, a file's last link, or
    the model's last frame."""
    if name in TOOL_FRAMES:
        return TOOL_FRAMES[name]
    info = robot_info(name) if is_robot_file(name) else None
    if info is not None and info.tool_frame and model.existFrame(info.tool_frame):
        return info.tool_frame
    return model.frames[-1].name


#: While set (by :func:`only_robot_files`), the only robot files that may be loaded: the app
#: sets it while it reads and applies a preset a client sent, so that a browser's preset
#: cannot make the server open a file (the server's own ``--robot`` stays allowed).
_ALLOWED_FILES: contextvars.ContextVar[frozenset | None] = contextvars.ContextVar(
    "allowed_robot_files", default=None
)
_PLAIN_NAME = re.compile(r"[A-Za-z0-9_-]{1,64}")


@contextlib.contextmanager
def only_robot_files(allowed=()):
    """Within the block, a robot named by a path other than those in ``allowed`` is refused
    (:class:`RobotError`) without touching the file system; plain example-robot-data names
    load as usual."""
    token = _ALLOWED_FILES.set(frozenset(a for a in allowed if isinstance(a, str) and a))
    try:
        yield
    finally:
        _ALLOWED_FILES.reset(token)


def _cache_key(name: str):
    if not isinstance(name, str) or not name:
        raise RobotError(f"robot must be an example-robot-data name or a file, got {name!r}")
    allowed = _ALLOWED_FILES.get()
    if allowed is not None and name not in allowed and not _PLAIN_NAME.fullmatch(name):
        raise RobotError(
            f"robot {name[:60]!r}: a preset sent by a client may name only an "
            "example-robot-data robot (a robot file is chosen with serve's --robot)"
        )
    if not is_robot_file(name):
        return name, None, ()
    path = Path(name).expanduser()
    if not path.is_file():
        raise RobotError(f"robot file {name} not found")
    path = path.resolve()
    return name, (str(path), path.stat().st_mtime_ns), tuple(str(p) for p in PACKAGE_PATHS)


@functools.lru_cache(maxsize=16)
def _load_cached(name: str, file, package_paths: tuple):
    if file is None:
        return _load_erd(name)
    path = Path(file[0])
    root = _parse_xml(path)
    if root.tag == "robot":
        return _load_urdf(name, path, root, [Path(p) for p in package_paths])
    if root.tag == "mujoco":
        return _load_mjcf(name, path, root)
    raise RobotError(
        f"{path}: neither URDF (<robot>) nor MJCF (<mujoco>); its root element is <{root.tag}>"
    )


def _parse_xml(path: Path):
    try:
        return ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise RobotError(f"{path}: not valid XML ({exc})") from None
    except OSError as exc:
        raise RobotError(f"{path}: cannot read ({exc.strerror or exc})") from None


@contextlib.contextmanager
def _captured_stderr(out: list):
    """Collect what C++ code (urdfdom, pinocchio's parsers) writes to fd 2 into ``out``."""
    try:
        saved = os.dup(2)
    except OSError:  # no fd 2: nothing to capture
        yield
        return
    with tempfile.TemporaryFile(mode="w+b") as tmp:
        os.dup2(tmp.fileno(), 2)
        try:
            yield
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            tmp.seek(0)
            out.append(tmp.read().decode("utf-8", "replace"))


def _first_error(text: str) -> str:
    for line in text.splitlines():
        line = line.strip()
        if line.startswith("Error:"):
            return line[len("Error:"):].strip()
    return ""


# -- URDF ------------------------------------------------------------------------------------
_MOVING = ("revolute", "continuous", "prismatic")


def _check_tree(path: Path, root, joint_tag="joint") -> None:
    """Refuse a floating base and a closed chain in a URDF (one line)."""
    parents: dict[str, str] = {}
    for joint in root.findall(joint_tag):
        jtype = joint.get("type", "")
        jname = joint.get("name", "?")
        if jtype in ("floating", "planar"):
            raise RobotError(
                f"{path}: joint {jname!r} is {jtype}: a floating base is not supported "
                "(only fixed-base arms)"
            )
        if jtype not in (*_MOVING, "fixed"):
            raise RobotError(f"{path}: joint {jname!r} has type {jtype!r}; allowed: "
                             "revolute, continuous, prismatic, fixed")
        child = joint.find("child")
        cname = child.get("link") if child is not None else None
        if cname in parents:
            raise RobotError(
                f"{path}: link {cname!r} has two parent joints ({parents[cname]!r}, "
                f"{jname!r}): a closed chain is not supported"
            )
        parents[cname] = jname
    links = {link.get("name") for link in root.findall("link")}
    roots = sorted(x for x in links if x not in parents)
    if len(roots) != 1:
        raise RobotError(f"{path}: {len(roots)} root links ({', '.join(roots[:4])}); "
                         "a robot has exactly one")


def _resolve_mesh(filename: str, folder: Path, package_paths: list[Path]) -> Path | None:
    """The file a URDF mesh reference names, by the search of the module docstring."""
    dirs = [folder, *folder.parents, *package_paths]
    if filename.startswith("package://"):
        pkg, _, rest = filename[len("package://"):].partition("/")
        for d in dirs:
            for cand in (d / pkg / rest, d / rest if d.name == pkg else None):
                if cand is not None and cand.is_file():
                    return cand
        return None
    if filename.startswith("file://"):
        filename = filename[len("file://"):]
    p = Path(filename)
    if p.is_absolute():
        return p if p.is_file() else None
    for d in dirs:
        if (d / p).is_file():
            return d / p
    return None


def _fill_urdf_defaults(root, notes: list) -> list[str]:
    """Fill the URDF's missing limits in place (continuous -> revolute, unbounded after the
    build); return the continuous joints' names."""
    continuous, ranged, effort, velocity = [], [], [], []
    for joint in root.findall("joint"):
        jtype = joint.get("type")
        if jtype not in _MOVING:
            continue
        name = joint.get("name", "?")
        kind = "prismatic" if jtype == "prismatic" else "revolute"
        limit = joint.find("limit")
        if limit is None:
            limit = ET.SubElement(joint, "limit")
        if jtype == "continuous":
            joint.set("type", "revolute")
            continuous.append(name)
            limit.set("lower", "-1")
            limit.set("upper", "1")
        else:
            try:
                lo, hi = float(limit.get("lower", "0")), float(limit.get("upper", "0"))
            except ValueError:
                lo = hi = 0.0
            if not lo < hi:
                r = DEFAULT_RANGE[kind]
                limit.set("lower", repr(-r))
                limit.set("upper", repr(r))
                ranged.append(name)
        for key, default, missing in (("effort", DEFAULT_EFFORT, effort),
                                      ("velocity", DEFAULT_VELOCITY[kind], velocity)):
            try:
                value = float(limit.get(key, "0"))
            except ValueError:
                value = 0.0
            if not (value > 0 and math.isfinite(value)):
                limit.set(key, repr(default))
                missing.append(name)
    if continuous:
        notes.append(f"continuous joints {', '.join(continuous)}: no position limits")
    if ranged:
        notes.append(f"no position limits given for {', '.join(ranged)}: ±π rad "
                     "(revolute) / ±0.5 m (prismatic) used")
    if effort:
        notes.append(f"no effort limit for {', '.join(effort)}: {DEFAULT_EFFORT:g} used "
                     "(not used by the simulation)")
    if velocity:
        notes.append(f"no velocity limit for {', '.join(velocity)}: π rad/s (revolute) / "
                     "1 m/s (prismatic) used")
    return continuous


def _load_urdf(name: str, path: Path, root, package_paths: list[Path]):
    _check_tree(path, root)
    moving = [j for j in root.findall("joint") if j.get("type") in _MOVING]
    if not 1 <= len(moving) <= MAX_JOINTS:
        names = ", ".join(j.get("name", "?") for j in moving)
        raise RobotError(f"{path}: {len(moving)} moving joints ({names}); allowed: 1 to "
                         f"{MAX_JOINTS} (make the others fixed in a copy of the file)")
    notes: list[str] = []
    continuous = _fill_urdf_defaults(root, notes)
    missing: list[str] = []
    for link in root.findall("link"):
        for collision in link.findall("collision"):
            link.remove(collision)  # the app draws visuals only
        for visual in link.findall("visual"):
            mesh = visual.find("geometry/mesh")
            if mesh is None:
                continue
            found = _resolve_mesh(mesh.get("filename", ""), path.parent, package_paths)
            if found is None:
                link.remove(visual)
                missing.append(link.get("name"))
            else:
                mesh.set("filename", str(found))
    for gazebo in root.findall("gazebo"):
        root.remove(gazebo)
    text = ET.tostring(root, encoding="unicode")
    err: list[str] = []
    try:
        with _captured_stderr(err):
            model = pin.buildModelFromXML(text)
            visual = pin.buildGeomFromUrdfString(model, text, pin.VISUAL)
    except (ValueError, RuntimeError) as exc:
        why = _first_error("".join(err)) or str(exc).strip().splitlines()[0]
        raise RobotError(f"{path}: not a valid URDF ({why})") from None
    for jname in continuous:
        jid = model.getJointId(jname)
        iq = model.joints[jid].idx_q
        model.lowerPositionLimit[iq] = -np.inf
        model.upperPositionLimit[iq] = np.inf
    return _finish(name, "urdf", path, model, visual, notes, sorted(set(missing)))


# -- MJCF ------------------------------------------------------------------------------------
def _load_mjcf(name: str, path: Path, root):
    for joint in root.iter("freejoint"):
        raise RobotError(f"{path}: body has a <freejoint>: a floating base is not supported "
                         "(only fixed-base arms)")
    slides = {}
    angle_deg = all(c.get("angle", "degree") == "degree" for c in root.iter("compiler"))
    for joint in root.iter("joint"):
        jtype = joint.get("type", "hinge")
        jname = joint.get("name", "?")
        if jtype == "free":
            raise RobotError(f"{path}: joint {jname!r} is free: a floating base is not "
                             "supported (only fixed-base arms)")
        if jtype not in ("hinge", "slide"):
            raise RobotError(f"{path}: joint {jname!r} has type {jtype!r}; allowed: hinge, "
                             "slide")
        if jtype == "slide" and joint.get("range"):
            slides[jname] = joint.get("range")
    for equality in root.iter("equality"):
        if len(equality):
            raise RobotError(f"{path}: <equality> constraints ({equality[0].tag}): a closed "
                             "chain is not supported")
    err: list[str] = []
    try:
        with _captured_stderr(err):
            model = pin.buildModelFromMJCF(str(path))
    except (ValueError, RuntimeError) as exc:
        why = _first_error("".join(err)) or str(exc).strip().splitlines()[0]
        raise RobotError(f"{path}: not a valid MJCF ({why})") from None
    notes: list[str] = []
    missing: list[str] = []
    try:
        with _captured_stderr(err):
            visual = pin.buildGeomFromMJCF(model, str(path), pin.VISUAL)
    except (ValueError, RuntimeError) as exc:
        visual = pin.GeometryModel()
        missing = [f.name for f in model.frames if f.type == pin.FrameType.BODY]
        notes.append(f"its visual geometry cannot be read ({str(exc).splitlines()[0]})")
    for jname, rng in slides.items():  # pinocchio converts a slide's range as angles too
        if angle_deg and model.existJointName(jname):
            lo, hi = (float(x) for x in rng.split()[:2])
            iq = model.joints[model.getJointId(jname)].idx_q
            model.lowerPositionLimit[iq], model.upperPositionLimit[iq] = lo, hi
    unbounded = [model.names[j] for j in range(1, model.njoints)
                 if not np.isfinite(model.lowerPositionLimit[model.joints[j].idx_q])]
    if unbounded:
        notes.append(f"joints without range {', '.join(unbounded)}: no position limits")
    for attr, label, note in (("effortLimit", "effort", " (not used by the simulation)"),
                              ("velocityLimit", "velocity", "")):
        arr = getattr(model, attr)
        bad = [j for j in range(1, model.njoints)
               if not (0 < arr[model.joints[j].idx_v] < np.inf)]
        for j in bad:
            prismatic = model.joints[j].shortname().startswith("JointModelP")
            kind = "prismatic" if prismatic else "revolute"
            arr[model.joints[j].idx_v] = (DEFAULT_EFFORT if attr == "effortLimit"
                                          else DEFAULT_VELOCITY[kind])
        if bad:
            value = (f"{DEFAULT_EFFORT:g}" if attr == "effortLimit"
                     else "π rad/s (hinge) / 1 m/s (slide)")
            notes.append(f"no {label} limit for {', '.join(model.names[j] for j in bad)}: "
                         f"{value} used{note}")
    return _finish(name, "mjcf", path, model, visual, notes, missing)


# -- both ------------------------------------------------------------------------------------
_ONE_DOF = ("JointModelRX", "JointModelRY", "JointModelRZ", "JointModelRevoluteUnaligned",
            "JointModelPX", "JointModelPY", "JointModelPZ", "JointModelPrismaticUnaligned")


def _finish(name, source, path, model, visual, notes, missing):
    for j in range(1, model.njoints):
        kind = model.joints[j].shortname()
        if kind not in _ONE_DOF:
            raise RobotError(f"{path}: joint {model.names[j]!r} is {kind}; only revolute and "
                             "prismatic joints are supported")
    if not 1 <= model.nv <= MAX_JOINTS:
        raise RobotError(f"{path}: {model.nv} joints; allowed: 1 to {MAX_JOINTS}")
    bodies = [f for f in model.frames if f.type == pin.FrameType.BODY]
    tool = bodies[-1].name if bodies else model.frames[-1].name
    notes.append(f"tool frame {tool!r} unless given (the last link; --tool-frame or "
                 "[plant] tool_frame to choose another)")
    lo, hi = np.asarray(model.lowerPositionLimit), np.asarray(model.upperPositionLimit)
    q_ref = np.zeros(model.nq)
    outside = (q_ref < lo) | (q_ref > hi)  # (an unbounded joint is never outside)
    q_ref[outside] = 0.5 * (lo[outside] + hi[outside])
    notes.append("q0 = zero" + (" (the middle of the limits where zero is outside them)"
                                if outside.any() else "") + " unless [plant] q0 is given")
    given = [k for k, a in (("friction", model.friction), ("damping", model.damping),
                            ("armature", model.armature)) if np.any(np.asarray(a) != 0)]
    notes.append("Coulomb friction, viscous friction and armature: "
                 + (f"the file's {', '.join(given)}, otherwise " if given else "")
                 + "zero unless the preset gives them")
    if missing:
        _add_capsules(model, visual, missing, tool)
        notes.append(f"meshes not found for {len(missing)} links ({', '.join(missing[:6])}"
                     + (", ..." if len(missing) > 6 else "") + "): drawn as capsules")
    elif not len(visual.geometryObjects):
        missing = [f.name for f in bodies]
        _add_capsules(model, visual, missing, tool)
        notes.append("no visual geometry: the links are drawn as capsules")
    info = RobotInfo(name, source, str(path), tuple(notes), tool, tuple(missing))
    return model, visual, q_ref, info


def _add_capsules(model, visual, links, tool: str) -> None:
    """Capsules for ``links``: from the origin of each link's joint to each child joint's
    origin, and to the tool frame when it is on that joint (``coal.Capsule``, its axis
    along z, its full length given, placed so it spans the segment)."""
    try:
        import coal as fcl
    except ImportError:  # pinocchio < 3.4 ships it as hppfcl
        import hppfcl as fcl

    joints = {model.frames[model.getFrameId(x)].parentJoint for x in links
              if model.existFrame(x)}
    tool_frame = model.frames[model.getFrameId(tool)] if model.existFrame(tool) else None
    for jid in sorted(joints):
        ends = [np.asarray(model.jointPlacements[c].translation, float)
                for c in range(1, model.njoints) if model.parents[c] == jid]
        if tool_frame is not None and tool_frame.parentJoint == jid:
            ends.append(np.asarray(tool_frame.placement.translation, float))
        for k, end in enumerate(ends):
            length = float(np.linalg.norm(end))
            if length < 1e-3:
                continue
            z = end / length
            x = np.cross(z, [1.0, 0.0, 0.0] if abs(z[0]) < 0.9 else [0.0, 1.0, 0.0])
            x /= np.linalg.norm(x)
            R = np.column_stack([x, np.cross(z, x), z])
            geom = pin.GeometryObject(
                f"capsule_{model.names[jid]}_{k}", jid,
                pin.SE3(R, 0.5 * end), fcl.Capsule(CAPSULE_RADIUS, length),
            )
            geom.meshColor = np.array([0.75, 0.75, 0.78, 1.0])
            visual.addGeometryObject(geom)


def _load_erd(name: str):
    import example_robot_data as erd

    try:
        robot = erd.load(name)
    except Exception as exc:  # noqa: BLE001 - the loader raises several types
        raise RobotError(
            f"robot = {name!r} cannot be loaded from example-robot-data ({exc})"
        ) from None
    model, visual = robot.model, robot.visual_model
    q_ref = np.array(robot.q0, dtype=float) if robot.q0 is not None else pin.neutral(model)
    lock = [model.getJointId(j) for j in LOCKED_JOINTS.get(name, ()) if model.existJointName(j)]
    if lock:
        model, (visual,) = pin.buildReducedModel(model, [visual], lock, q_ref)
        keep = [
            i for i in range(robot.model.nq) if not any(robot.model.idx_qs[j] == i for j in lock)
        ]
        q_ref = q_ref[keep]
    if model.nq != model.nv or model.joints[1].shortname() in ("JointModelFreeFlyer",):
        raise RobotError(f"robot = {name!r} is not a fixed-base arm with 1-DOF joints")
    return model, visual, q_ref, RobotInfo(name, "example-robot-data", None, ())
