"""The 3D scene: arms from pinocchio's visual meshes, ghosts, hand spring, force arrows,
environment. Drawing only: it reads :meth:`app.server.sim.Simulation.snapshot`.

Each lane's arm sits under ``/lane<i>`` at the lane's base offset. Every visual geometry
of the pinocchio visual model becomes a frame ``/lane<i>/link<g>`` posed from forward
kinematics, holding the coloured mesh (GLB, materials of the .dae kept) and a red copy
that is shown instead while the joint driving that link saturates (``|τ| = F``). The
ghost ``/lane<i>/ghost/link<g>`` is a translucent copy posed at the virtual object's
configuration ``p_d``.
"""

from __future__ import annotations

import functools
import io
import logging
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

log = logging.getLogger(__name__)

#: Arrow length per newton of hand force [m/N].
FORCE_SCALE = 0.004
#: Joint motion [rad] below which a redraw of the arm is skipped (≈ 0.1 mm at the tool).
POSE_TOLERANCE = 2e-4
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


def _wxyz(rotation: np.ndarray) -> np.ndarray:
    q = pin.Quaternion(rotation)
    return np.array([q.w, q.x, q.y, q.z])


class LaneView:
    """The scene nodes of one lane (arm, red copies, ghost, spring, arrow, label)."""

    def __init__(
        self,
        scene,
        index: int,
        name: str,
        model,
        visual_model,
        offset: np.ndarray,
        ghost: bool = True,
    ) -> None:
        self.scene, self.model, self.visual_model = scene, model, visual_model
        self.data = model.createData()
        self.root = f"/lane{index}"
        self.offset = np.asarray(offset, float)
        scene.add_frame(self.root, show_axes=False, position=tuple(self.offset))
        self.geoms: list[tuple[int, Any, Any, Any]] = []  # (geom index, frame, mesh, red)
        self.ghosts: list[tuple[int, Any]] = []
        self.joint_of_geom: list[int] = []
        for gi, geom in enumerate(visual_model.geometryObjects):
            path = getattr(geom, "meshPath", "")
            if not path or not Path(path).is_file():
                continue
            try:
                glb, verts, faces = load_mesh(path, tuple(float(s) for s in geom.meshScale))
            except Exception as exc:  # noqa: BLE001 - one bad mesh must not hide the arm
                log.warning("cannot load mesh %s: %s", path, exc)
                continue
            frame = scene.add_frame(f"{self.root}/link{gi}", show_axes=False)
            mesh = scene.add_glb(f"{self.root}/link{gi}/mesh", glb)
            red = scene.add_mesh_simple(
                f"{self.root}/link{gi}/red", verts, faces, color=RED, visible=False
            )
            self.geoms.append((gi, frame, mesh, red))
            self.joint_of_geom.append(int(geom.parentJoint))
            if ghost:
                gframe = scene.add_frame(f"{self.root}/ghost/link{gi}", show_axes=False)
                scene.add_mesh_simple(
                    f"{self.root}/ghost/link{gi}/mesh",
                    verts,
                    faces,
                    color=GHOST,
                    opacity=0.28,
                    cast_shadow=False,
                    receive_shadow=False,
                )
                self.ghosts.append((gi, gframe))
        self.label = scene.add_label(
            f"{self.root}/label",
            name,
            position=(0.0, 0.0, 0.85),
            anchor="bottom-center",
            font_screen_scale=1.3,
        )
        self.spring = scene.add_line_segments(
            f"{self.root}/spring", np.zeros((1, 2, 3)), SPRING, thickness=0.01, visible=False
        )
        self.arrow = scene.add_arrows(
            f"{self.root}/force",
            np.zeros((1, 2, 3)),
            FORCE,
            shaft_radius=0.008,
            head_radius=0.02,
            head_length=0.04,
            visible=False,
        )
        self.target = scene.add_icosphere(
            f"{self.root}/target", radius=0.02, color=SPRING, visible=False
        )
        self._red_state = [False] * len(self.geoms)
        self._last_q: np.ndarray | None = None
        self._last_qd: np.ndarray | None = None

    def _poses(self, q: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
        pin.forwardKinematics(self.model, self.data, q)
        out = []
        for gi, *_ in self.geoms:
            geom = self.visual_model.geometryObjects[gi]
            M = self.data.oMi[geom.parentJoint] * geom.placement
            out.append((M.translation.copy(), _wxyz(M.rotation)))
        return out

    def update(self, lane: dict[str, Any]) -> None:
        """Pose the arm and the ghost, colour saturating links, draw spring and arrow."""
        q = lane["q"]
        if not np.all(np.isfinite(q)):
            return
        if self._last_q is None or np.max(np.abs(q - self._last_q)) > POSE_TOLERANCE:
            for (gi, frame, _, _), (p, wxyz) in zip(self.geoms, self._poses(q)):
                frame.position, frame.wxyz = p, wxyz
            self._last_q = q.copy()
        q_d = lane["q_d"]
        if (
            self.ghosts
            and np.all(np.isfinite(q_d))
            and (self._last_qd is None or np.max(np.abs(q_d - self._last_qd)) > POSE_TOLERANCE)
        ):
            for (gi, gframe), (p, wxyz) in zip(self.ghosts, self._poses(q_d)):
                gframe.position, gframe.wxyz = p, wxyz
            self._last_qd = q_d.copy()
        self._saturation(lane)
        self._interaction(lane)

    def _saturation(self, lane: dict[str, Any]) -> None:
        saturated = {int(j) for j, s in zip(lane["active_joints"], lane["saturated"]) if s}
        for k, ((gi, _, mesh, red), jid) in enumerate(zip(self.geoms, self.joint_of_geom)):
            on = jid >= 1 and int(self.model.joints[jid].idx_q) in saturated
            if on != self._red_state[k]:
                red.visible, mesh.visible = on, not on
                self._red_state[k] = on

    def _interaction(self, lane: dict[str, Any]) -> None:
        tool, target = lane["tool"], lane["hand_target"]
        if target is None or not np.all(np.isfinite(target)):
            if self.spring.visible:
                self.spring.visible = self.arrow.visible = self.target.visible = False
            return
        self.spring.points = np.array([[tool, target]], np.float32)
        self.target.position = target
        on_robot = -lane["f_hand"]  # the hand's force on the robot (f_hand is robot -> hand)
        norm = float(np.linalg.norm(on_robot))
        show_arrow = norm > 0.05
        if show_arrow:
            self.arrow.points = np.array([[tool, tool + on_robot * FORCE_SCALE]], np.float32)
        if not self.spring.visible:
            self.spring.visible = self.target.visible = True
        if self.arrow.visible != show_arrow:
            self.arrow.visible = show_arrow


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
