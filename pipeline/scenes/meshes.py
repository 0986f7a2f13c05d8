"""Mesh geometry of scene shapes, as numpy arrays (for USD export and scene checks).

Files (obj, ply, serialized) are read with Mitsuba itself, so the geometry is exactly what the
renderer sees; analytic shapes (rectangle, cube, disk, sphere, cylinder) are tessellated in their
local frame. Positions are in the shape's local frame; apply its ``to_world`` to place them.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pipeline.errors import InputError
from pipeline.scenes.model import Plugin, SceneDesc

FILE_SHAPES = ("obj", "ply", "serialized")


@dataclass
class MeshData:
    vertices: np.ndarray
    faces: np.ndarray
    normals: np.ndarray | None = None
    uvs: np.ndarray | None = None


def _rectangle() -> MeshData:
    v = np.array([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]], dtype=np.float64)
    return MeshData(v, np.array([[0, 1, 2], [0, 2, 3]]), np.tile([0.0, 0, 1], (4, 1)),
                    np.array([[0, 0], [1, 0], [1, 1], [0, 1]], dtype=np.float64))


def _cube() -> MeshData:
    verts, faces, normals, uvs = [], [], [], []
    for axis in range(3):
        for sign in (-1.0, 1.0):
            rect = _rectangle()
            n = np.zeros(3)
            n[axis] = sign
            # Rotate the +z rectangle onto face (axis, sign), keeping it outward facing.
            u_axis, v_axis = [(1, 2), (2, 0), (0, 1)][axis]
            p = np.zeros((4, 3))
            p[:, axis] = sign
            p[:, u_axis] = rect.vertices[:, 0]
            p[:, v_axis] = rect.vertices[:, 1] * sign
            base = len(verts) * 4
            verts.append(p)
            faces.append(rect.faces + base)
            normals.append(np.tile(n, (4, 1)))
            uvs.append(rect.uvs)
    return MeshData(np.concatenate(verts), np.concatenate(faces), np.concatenate(normals),
                    np.concatenate(uvs))


def _disk(n: int = 64) -> MeshData:
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    v = np.concatenate([[[0.0, 0, 0]], np.stack([np.cos(t), np.sin(t), np.zeros(n)], -1)])
    f = np.stack([np.zeros(n, int), 1 + np.arange(n), 1 + (np.arange(n) + 1) % n], -1)
    return MeshData(v, f, np.tile([0.0, 0, 1], (n + 1, 1)), (v[:, :2] + 1) / 2)


def _sphere(center: np.ndarray, radius: float, n: int = 24) -> MeshData:
    th = np.linspace(0, np.pi, n + 1)
    ph = np.linspace(0, 2 * np.pi, 2 * n + 1)
    t, p = np.meshgrid(th, ph, indexing="ij")
    d = np.stack([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)], -1).reshape(-1, 3)
    idx = np.arange((n + 1) * (2 * n + 1)).reshape(n + 1, 2 * n + 1)
    a, b, c, e = idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]
    f = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3),
                        np.stack([a, c, e], -1).reshape(-1, 3)])
    uv = np.stack([p / (2 * np.pi), 1 - t / np.pi], -1).reshape(-1, 2)
    return MeshData(center + radius * d, f, d, uv)


def _cylinder(p0: np.ndarray, p1: np.ndarray, radius: float, n: int = 48) -> MeshData:
    axis = p1 - p0
    length = np.linalg.norm(axis)
    w = axis / length
    a = np.cross(w, [1.0, 0, 0] if abs(w[0]) < 0.9 else [0, 1.0, 0])
    a /= np.linalg.norm(a)
    b = np.cross(w, a)
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    ring = np.cos(t)[:, None] * a + np.sin(t)[:, None] * b
    v = np.concatenate([p0 + radius * ring, p1 + radius * ring])
    i = np.arange(n)
    j = (i + 1) % n
    f = np.concatenate([np.stack([i, j, n + j], -1), np.stack([i, n + j, n + i], -1)])
    uv = np.concatenate([np.stack([i / n, np.zeros(n)], -1), np.stack([i / n, np.ones(n)], -1)])
    return MeshData(v, f, np.concatenate([ring, ring]), uv)


def _from_mitsuba(scene: SceneDesc, shape: Plugin) -> MeshData:
    import mitsuba as mi

    props: dict = {"type": shape.type, "filename": str(scene.base_dir / shape.props["filename"])}
    for k in ("shape_index", "face_normals", "flip_normals"):
        if k in shape.props:
            props[k] = shape.props[k]
    try:
        mesh = mi.load_dict(props)
    except Exception as e:
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise InputError(f"{props['filename']}: cannot read mesh: {first}") from None
    import drjit as dr

    params = mi.traverse(mesh)

    def arr(key: str, width: int) -> np.ndarray | None:
        if key not in params or dr.width(params[key]) == 0:
            return None
        return np.asarray(params[key], dtype=np.float64).reshape(-1, width)

    faces = np.asarray(params["faces"], dtype=np.int64).reshape(-1, 3)
    return MeshData(arr("vertex_positions", 3), faces, arr("vertex_normals", 3),
                    arr("vertex_texcoords", 2))


def shape_mesh(scene: SceneDesc, shape: Plugin) -> MeshData:
    """The geometry of ``shape`` in its local frame (Mitsuba must be initialized for files)."""
    t = shape.type
    if t in FILE_SHAPES:
        path = scene.base_dir / str(shape.props.get("filename", ""))
        if not Path(path).is_file():
            raise InputError(f"{path}: mesh file not found (shape {shape.id or t})")
        return _from_mitsuba(scene, shape)
    if t == "rectangle":
        return _rectangle()
    if t == "cube":
        return _cube()
    if t == "disk":
        return _disk()
    if t == "sphere":
        c = shape.props.get("center")
        center = np.array(c.value if c is not None else (0.0, 0, 0))
        return _sphere(center, float(shape.props.get("radius", 1.0)))
    if t == "cylinder":
        p0 = shape.props.get("p0")
        p1 = shape.props.get("p1")
        return _cylinder(np.array(p0.value if p0 else (0.0, 0, 0)),
                         np.array(p1.value if p1 else (0.0, 0, 1)),
                         float(shape.props.get("radius", 1.0)))
    raise InputError(f"shape {shape.id or t}: cannot tessellate a '{t}' shape")
