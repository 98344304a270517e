"""Meshes for pinocchio's primitive visual geometries (capsule, cylinder, box, sphere).

An MJCF robot's visuals are primitives, and :mod:`plants.robots` draws the links of a
URDF whose meshes are missing as capsules; :class:`app.server.scene.ArmsView` draws them
as it draws mesh files, through :func:`primitive_mesh`.
"""

from __future__ import annotations

import functools
import io

import numpy as np


def primitive_mesh(geom) -> tuple[bytes, np.ndarray, np.ndarray] | None:
    """``(glb bytes, vertices (V,3), faces (F,3))`` of a primitive ``GeometryObject``, in
    its own frame, coloured with its ``meshColor``; None for anything else (a mesh)."""
    shape = geom.geometry
    kind = type(shape).__name__
    if kind == "Capsule":
        key = (kind, float(shape.radius), 2.0 * float(shape.halfLength))
    elif kind == "Cylinder":
        key = (kind, float(shape.radius), 2.0 * float(shape.halfLength))
    elif kind == "Box":
        key = (kind, *(2.0 * np.asarray(shape.halfSide, float)))
    elif kind == "Sphere":
        key = (kind, float(shape.radius))
    else:
        return None
    color = tuple(int(round(255 * float(c))) for c in np.clip(geom.meshColor, 0.0, 1.0))
    return _mesh(key, color)


@functools.lru_cache(maxsize=128)
def _mesh(key: tuple, color: tuple) -> tuple[bytes, np.ndarray, np.ndarray]:
    import trimesh

    kind = key[0]
    if kind == "Capsule":  # trimesh's capsule: height between the caps' centres, along z
        m = trimesh.creation.capsule(height=key[2], radius=key[1], count=[16, 16])
    elif kind == "Cylinder":
        m = trimesh.creation.cylinder(radius=key[1], height=key[2], sections=24)
    elif kind == "Box":
        m = trimesh.creation.box(extents=key[1:4])
    else:
        m = trimesh.creation.icosphere(subdivisions=2, radius=key[1])
    m.visual.face_colors = np.tile(np.array(color, np.uint8), (len(m.faces), 1))
    with io.BytesIO() as buf:
        m.export(buf, file_type="glb")
        glb = buf.getvalue()
    return glb, np.asarray(m.vertices, np.float32), np.asarray(m.faces, np.uint32)
