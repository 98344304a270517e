"""The 3D scene: arms from pinocchio's visual meshes, ghosts, hand spring, force arrows,
environment. Drawing only: it reads :meth:`app.sim.Simulation.snapshot`.

The arms of all lanes are drawn with batched instances, one node per visual geometry
(link) of the pinocchio visual model, one instance per lane, so a frame costs a few
array updates however many lanes run:

* ``/arms/link<g>``: the coloured mesh (GLB, the .dae materials kept) posed by forward
  kinematics at the lane's base offset (the plant's compiled chain,
  :func:`plants.arm_physics.chain_fk`, for a revolute serial arm; else pinocchio's
  ``updateGeometryPlacements``), positions and orientations in one message per node;
* ``/arms/red<g>``: a red copy shown instead (instance scale 1 vs 0) while the joint that
  drives the link saturates (``|τ| = F``);
* ``/arms/ghost<g>``: a translucent copy at the virtual object's configuration ``p_d``.

Per lane, ``/lane<i>`` (at the base offset) holds the label and the environment;
``/marks`` the hand springs (lines from the tool to the hand target), the targets and the
hand-force arrows of all lanes (:class:`MarksView`).
"""

from __future__ import annotations

import functools
import io
import logging
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from app.server.primitives import primitive_mesh

log = logging.getLogger(__name__)

#: Arrow length per newton of hand force [m/N].
FORCE_SCALE = 0.004
#: Joint motion [rad] below which a redraw of the arm is skipped (≈ 0.1 mm at the tool).
POSE_TOLERANCE = 2e-4
#: Motion [m] of the tool, hand target or arrow tip below which the marks are not redrawn.
MARK_TOLERANCE = 5e-4
RED = (230, 40, 40)
GHOST = (90, 170, 255)
SPRING = (250, 200, 40)
FORCE = (240, 90, 20)
ENV_COLOR = (170, 175, 185)


@functools.lru_cache(maxsize=64)
def load_mesh(path: str, scale: tuple[float, float, float]) -> tuple[bytes, np.ndarray, np.ndarray]:
    """A visual mesh file as ``(glb bytes with its materials, vertices (V,3), faces (F,3))``."""
    import trimesh

    scene = trimesh.load(path, force="scene")
    if scale != (1.0, 1.0, 1.0):
        scene.apply_transform(np.diag([*scale, 1.0]))
    mesh = scene.to_geometry() if hasattr(scene, "to_geometry") else scene.dump(concatenate=True)
    with io.BytesIO() as buf:
        scene.export(buf, file_type="glb")
        glb = buf.getvalue()
    return glb, np.asarray(mesh.vertices, np.float32), np.asarray(mesh.faces, np.uint32)


def set_props(handle, **values: np.ndarray) -> None:
    """Set several array properties of one scene node in ONE update message.

    viser's own setters send a message per property (``handle.batched_positions = ...``
    then ``handle.batched_wxyzs = ...`` is two), and each costs a type check and a queue
    push; a frame of three arms with ghosts set ~30 of them. Its update message carries a
    dict of properties, so this stores the values in the handle's props as the setter does
    (same dtype, in place) and queues one message for all of them. If viser's internals
    differ (another version), it falls back to the public setters.
    """
    try:
        from viser import _messages

        impl = handle._impl
        props, queue = impl.props, impl.api._queue_scene_message
        if impl.removed:
            raise RuntimeError(f"cannot update the removed node {impl.name!r}")
        wire = {}
        for name, value in values.items():
            current = getattr(props, name)
            value = np.asarray(value, dtype=current.dtype)
            if value.shape == current.shape:
                current[...] = value
            else:
                setattr(props, name, value.copy())
            wire[name] = value.copy()  # the message must alias neither caller nor props
        queue(_messages.SceneNodeUpdateMessage(impl.name, wire))
    except (AttributeError, ImportError):  # pragma: no cover - another viser
        for name, value in values.items():
            setattr(handle, name, value)


def _wxyz(rotation: np.ndarray) -> np.ndarray:
    q = pin.Quaternion(rotation)
    return np.array([q.w, q.x, q.y, q.z])


def _wxyz_batch(rotations: np.ndarray) -> np.ndarray:
    """Quaternions (w, x, y, z) of rotation matrices (..., 3, 3), vectorised.

    Magnitudes from the diagonal, signs from the off-diagonal differences (w >= 0); exact
    for proper rotations up to rounding, and ``q`` vs ``-q`` is the same rotation anyway.
    """
    R = np.asarray(rotations, float)
    r00, r11, r22 = R[..., 0, 0], R[..., 1, 1], R[..., 2, 2]
    w = 0.5 * np.sqrt(np.maximum(0.0, 1.0 + r00 + r11 + r22))
    x = 0.5 * np.sqrt(np.maximum(0.0, 1.0 + r00 - r11 - r22))
    y = 0.5 * np.sqrt(np.maximum(0.0, 1.0 - r00 + r11 - r22))
    z = 0.5 * np.sqrt(np.maximum(0.0, 1.0 - r00 - r11 + r22))
    x = np.copysign(x, R[..., 2, 1] - R[..., 1, 2])
    y = np.copysign(y, R[..., 0, 2] - R[..., 2, 0])
    z = np.copysign(z, R[..., 1, 0] - R[..., 0, 1])
    q = np.stack([w, x, y, z], axis=-1)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


class ArmsView:
    """Every lane's arm, red saturation copy and ghost, as batched instances per link."""

    def __init__(self, scene, model, visual_model, offsets: np.ndarray, ghost: bool = True) -> None:
        self.scene, self.model, self.visual_model = scene, model, visual_model
        self.data = model.createData()
        self.offsets = np.asarray(offsets, float).reshape(-1, 3)
        n = len(self.offsets)
        eye = np.tile(np.array([1.0, 0.0, 0.0, 0.0], np.float32), (n, 1))
        zero = np.zeros((n, 3), np.float32)
        self.links: list[dict[str, Any]] = []
        for gi, geom in enumerate(visual_model.geometryObjects):
            path = getattr(geom, "meshPath", "")
            try:
                if path and Path(path).is_file():
                    glb, verts, faces = load_mesh(path, tuple(float(x) for x in geom.meshScale))
                else:  # a capsule, cylinder, box or sphere (an MJCF's, or a missing mesh's)
                    prim = primitive_mesh(geom)
                    if prim is None:
                        continue
                    glb, verts, faces = prim
            except Exception as exc:  # noqa: BLE001 - one bad mesh must not hide the arm
                log.warning("cannot load mesh %s: %s", path, exc)
                continue
            jid = int(geom.parentJoint)
            link = {
                "gi": gi,
                "joint_q": int(model.joints[jid].idx_q) if jid >= 1 else -1,
                "mesh": scene.add_batched_glb(
                    f"/arms/link{gi}",
                    glb,
                    eye,
                    zero,
                    batched_scales=np.ones(n, np.float32),
                    lod="off",
                ),
                "red": scene.add_batched_meshes_simple(
                    f"/arms/red{gi}",
                    verts,
                    faces,
                    eye,
                    zero,
                    batched_scales=np.zeros(n, np.float32),
                    batched_colors=RED,
                    lod="off",
                    visible=False,
                ),
                "ghost": scene.add_batched_meshes_simple(
                    f"/arms/ghost{gi}",
                    verts,
                    faces,
                    eye,
                    zero,
                    batched_colors=GHOST,
                    opacity=0.28,
                    lod="off",
                    cast_shadow=False,
                    receive_shadow=False,
                    visible=ghost,
                ),
                "red_on": np.zeros(n, bool),
                "static": jid == 0,  # fixed to the base: posed once
                "posed": False,
            }
            self.links.append(link)
        self._last_q: np.ndarray | None = None
        self._last_qd: np.ndarray | None = None
        self._frame = 0
        self.geometry_data = pin.GeometryData(visual_model)
        self._gids = [link["gi"] for link in self.links]
        self._chain = self._compiled_chain()
        # the q index of each link's joint (-1, the last column of _red_flags: the base)
        self._link_joint = np.array([link["joint_q"] for link in self.links], int)

    def _compiled_chain(self):
        """For a serial chain of revolute joints: ``(KIN, rows, R_g, t_g)`` to pose the links
        with the plant's compiled forward kinematics (:func:`plants.arm_physics.chain_fk`):
        the chain's layout, each link's row in it (-1: fixed to the base) and its placement
        in its joint; None otherwise (then pinocchio's ``updateGeometryPlacements``)."""
        from plants import arm_physics
        model = self.model
        if not arm_physics.AVAILABLE or not self.links:
            return None
        last = model.njoints - 1
        frames = [i for i, f in enumerate(model.frames) if f.parentJoint == last]
        if not frames:
            return None
        chain = arm_physics.kinematic_chain(model, frames[-1])
        if chain is None:
            return None
        joints, j = [], last
        while j > 0:
            joints.append(j)
            j = model.parents[j]
        joints.reverse()
        geoms = self.visual_model.geometryObjects
        rows, R, t = [], [], []
        for gi in self._gids:
            geom = geoms[gi]
            jid = int(geom.parentJoint)
            if jid != 0 and jid not in joints:
                return None
            rows.append(joints.index(jid) if jid else -1)
            R.append(np.asarray(geom.placement.rotation, float))
            t.append(np.asarray(geom.placement.translation, float))
        KIN = np.ascontiguousarray(chain[0])
        return KIN, np.array(rows), np.array(R), np.array(t)

    def _poses(self, qs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Positions (N, G, 3) and quaternions (N, G, 4) of every link of every lane."""
        if self._chain is not None:
            return self._poses_compiled(qs)
        n, g = len(qs), len(self.links)
        pos = np.empty((n, g, 3))
        rots = np.empty((n, g, 3, 3))
        oMg = self.geometry_data.oMg
        for i, q in enumerate(qs):
            pin.forwardKinematics(self.model, self.data, q)
            pin.updateGeometryPlacements(self.model, self.data, self.visual_model,
                                         self.geometry_data)
            for k, gi in enumerate(self._gids):
                M = oMg[gi]
                pos[i, k] = M.translation
                rots[i, k] = M.rotation
        pos += self.offsets[:, None, :]
        return pos.astype(np.float32), _wxyz_batch(rots).astype(np.float32)

    def _poses_compiled(self, qs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`_poses` by the compiled chain: each link is its joint's pose times its
        placement (what ``updateGeometryPlacements`` computes; tested against it)."""
        from plants.arm_physics import chain_fk

        KIN, rows, Rg, tg = self._chain
        n, nc = len(qs), KIN.shape[0]
        oR = np.empty((n, nc + 1, 3, 3))  # the last row: the base (identity at the origin)
        op = np.empty((n, nc + 1, 3))
        oR[:, nc], op[:, nc] = np.eye(3), 0.0
        for i in range(n):
            chain_fk(KIN, np.ascontiguousarray(qs[i], dtype=np.float64), oR[i, :nc], op[i, :nc])
        Rj, pj = oR[:, rows], op[:, rows]  # (N, G, ...); row -1 picks the base
        pos = pj + np.einsum("ngab,gb->nga", Rj, tg) + self.offsets[:, None, :]
        rot = Rj @ Rg
        return pos.astype(np.float32), _wxyz_batch(rot).astype(np.float32)

    def _red_flags(self, lanes: list[dict[str, Any]], nq: int) -> np.ndarray:
        """``(lanes, links)`` bools: the joint that drives the link saturates in that lane."""
        sat = np.zeros((len(lanes), nq + 1), bool)  # the last column: links on the base
        for i, lane in enumerate(lanes):
            sat[i, np.asarray(lane["active_joints"])[np.asarray(lane["saturated"], bool)]] = True
        return sat[:, self._link_joint]

    @staticmethod
    def _moved(qs: np.ndarray, last: np.ndarray | None) -> bool:
        return (
            last is None
            or last.shape != qs.shape
            or float(np.max(np.abs(qs - last))) > POSE_TOLERANCE
        )

    def update(self, lanes: list[dict[str, Any]]) -> None:
        """Pose the arms and ghosts, show the red copy of saturating links."""
        qs = np.array([lane["q"] for lane in lanes], float)
        qds = np.array([lane["q_d"] for lane in lanes], float)
        qs = np.where(np.isfinite(qs), qs, self._last_q if self._last_q is not None else 0.0)
        qds = np.where(np.isfinite(qds), qds, qs)
        red = self._red_flags(lanes, qs.shape[1])  # (lanes, links): link's joint saturates
        moved = self._moved(qs, self._last_q)
        if moved:
            pos, rot = self._poses(qs)
            self._last_q = qs
        for k, link in enumerate(self.links):
            red_on = red[:, k]
            red_changed = bool((red_on != link["red_on"]).any())
            if moved and not (link["static"] and link["posed"]):
                link["posed"] = True
                set_props(link["mesh"], batched_positions=pos[:, k], batched_wxyzs=rot[:, k])
                if red_on.any() or red_changed:
                    set_props(link["red"], batched_positions=pos[:, k], batched_wxyzs=rot[:, k])
            if red_changed:
                link["mesh"].batched_scales = (~red_on).astype(np.float32)
                link["red"].batched_scales = red_on.astype(np.float32)
                link["red"].visible = bool(red_on.any())  # no hidden triangles to draw
                link["red_on"] = red_on
        self._frame += 1
        # the ghost at half the frame rate: it is a guide, and this halves its messages
        if (self._frame % 2 == 0 or self._last_qd is None) and self._moved(qds, self._last_qd):
            gpos, grot = self._poses(qds)
            first = self._last_qd is None
            for k, link in enumerate(self.links):
                if link["static"] and not first:
                    continue
                set_props(link["ghost"], batched_positions=gpos[:, k], batched_wxyzs=grot[:, k])
            self._last_qd = qds

    def remove(self) -> None:
        """Take the arms out of the scene."""
        self.scene.remove_by_name("/arms")


class LaneView:
    """One lane's frame ``/lane<i>`` at its base offset (the environment is drawn under it)
    and its label."""

    def __init__(self, scene, index: int, name: str, offset: np.ndarray) -> None:
        self.scene = scene
        self.root = f"/lane{index}"
        self.offset = np.asarray(offset, float)
        scene.add_frame(self.root, show_axes=False, position=tuple(self.offset))
        self.label = scene.add_label(
            f"{self.root}/label",
            name,
            position=(0.0, 0.0, 0.85),
            anchor="bottom-center",
            font_screen_scale=1.3,
        )


@functools.lru_cache(maxsize=4)
def _sphere(radius: float) -> tuple[np.ndarray, np.ndarray]:
    import trimesh

    m = trimesh.creation.icosphere(subdivisions=2, radius=radius)
    return np.asarray(m.vertices, np.float32), np.asarray(m.faces, np.uint32)


class MarksView:
    """Every lane's hand marks, in the world frame: the spring from the tool to the hand
    target (one line-segments node, a segment per lane), the target (batched spheres, one
    instance per lane) and the hand's force on the robot (an arrow per lane, hidden below
    0.05 N). A frame sends one message for the springs, one for the targets and one per
    arrow that moved; nothing while no mark moved by :data:`MARK_TOLERANCE`."""

    def __init__(self, scene, offsets: np.ndarray) -> None:
        self.offsets = np.asarray(offsets, float).reshape(-1, 3)
        n = len(self.offsets)
        self.springs = scene.add_line_segments(
            "/marks/springs", np.zeros((n, 2, 3), np.float32), SPRING, thickness=0.01,
            visible=False,
        )
        verts, faces = _sphere(0.02)
        self.targets = scene.add_batched_meshes_simple(
            "/marks/targets", verts, faces,
            np.tile(np.array([1.0, 0.0, 0.0, 0.0], np.float32), (n, 1)),
            np.zeros((n, 3), np.float32), batched_scales=np.zeros(n, np.float32),
            batched_colors=SPRING, lod="off", cast_shadow=False, receive_shadow=False,
            visible=False,
        )
        self.arrows = [
            scene.add_arrows(
                f"/marks/force{i}", np.zeros((1, 2, 3)), FORCE, shaft_radius=0.008,
                head_radius=0.02, head_length=0.04, visible=False,
            )
            for i in range(n)
        ]
        self._last: np.ndarray | None = None  # (lanes, 9): tool, target, force tip offset
        self._held = np.zeros(n, bool)  # lanes whose hand holds a target

    def update(self, lanes: list[dict[str, Any]]) -> None:
        """Springs, targets and force arrows of ``lanes`` (snapshot entries)."""
        n = len(self.offsets)
        rows = []
        for lane in lanes[:n]:
            target = lane["hand_target"]
            if target is None:
                rows.append(None)
            else:  # tool, target, the arrow (f_hand is robot -> hand: the robot feels -f)
                rows.append(np.concatenate([lane["tool"], target, lane["f_hand"]]))
        held = np.array([r is not None for r in rows] + [False] * (n - len(rows)))
        key = np.zeros((n, 9))
        if held.any():
            key[held] = np.array([r for r in rows if r is not None])
            key[:, 6:] *= -FORCE_SCALE
            held &= np.isfinite(key).all(axis=1)  # a diverged lane draws no marks
        last, was = self._last, self._held
        same = np.array_equal(held, was)
        if same and last is not None:
            moved = np.abs(key - last).max(axis=1) >= MARK_TOLERANCE
            moved &= held
            if not moved.any():
                return
        else:
            moved = held.copy()
        self._last, self._held = key, held
        if not held.any():
            self.springs.visible = self.targets.visible = False
            for arrow in self.arrows:
                arrow.visible = False
            return
        tool = key[:, :3] + self.offsets
        target = np.where(held[:, None], key[:, 3:6] + self.offsets, tool)  # no hand: 0 long
        set_props(self.springs, points=np.stack([tool, target], axis=1))
        set_props(self.targets, batched_positions=target, batched_scales=held.astype(np.float32))
        if not same or not self.springs.visible:
            self.springs.visible = self.targets.visible = True
        tip = key[:, 6:]
        shown = held & ((tip * tip).sum(axis=1) > (0.05 * FORCE_SCALE) ** 2)
        for i, arrow in enumerate(self.arrows):
            if shown[i] and moved[i]:
                set_props(arrow, points=np.array([[tool[i], tool[i] + tip[i]]]))
            if arrow.visible != shown[i]:
                arrow.visible = bool(shown[i])

    def remove(self, scene) -> None:
        """Take the marks out of the scene."""
        scene.remove_by_name("/marks")


def add_environment(scene, root: str, env) -> list:
    """Draw one lane's environment object under ``root``: a :class:`plants.task_env.PlaneWall`
    as a translucent 1.2 m panel, a :class:`plants.task_env.Pole` as a cylinder."""
    nodes = []
    if env is None:
        return nodes
    color = (200, 120, 90) if getattr(env, "law", "linear") == "rubber" else ENV_COLOR
    if hasattr(env, "normal") and hasattr(env, "point"):
        normal = np.asarray(env.normal, float)
        normal = normal / (np.linalg.norm(normal) or 1.0)
        point = np.asarray(env.point, float)
        R = _frame_from_z(normal)
        center = point - normal * 0.005
        if abs(normal[2]) < 0.5:  # a vertical wall: stand the panel on the floor
            center[2] = 0.6
        nodes.append(
            scene.add_box(
                f"{root}/env",
                dimensions=(1.2, 1.2, 0.01),
                color=color,
                opacity=0.45,
                wxyz=_wxyz(R),
                position=tuple(center),
            )
        )
    elif hasattr(env, "center") and hasattr(env, "radius"):
        z0, z1 = max(float(env.z_min), 0.0), min(float(env.z_max), 1.4)
        if z1 > z0:
            c = env.center
            nodes.append(
                scene.add_cylinder(
                    f"{root}/env",
                    radius=float(env.radius),
                    height=z1 - z0,
                    color=color,
                    position=(float(c[0]), float(c[1]), (z0 + z1) / 2),
                )
            )
    return nodes


def _frame_from_z(z: np.ndarray) -> np.ndarray:
    """A rotation whose z axis is ``z`` (unit)."""
    a = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(a, z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return np.column_stack([x, y, z])
