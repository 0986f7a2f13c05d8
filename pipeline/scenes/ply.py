"""Binary PLY meshes with normals and UVs, in the layout Mitsuba 3's ``ply`` loader reads.

Written by hand (numpy) rather than through a library so the bytes depend only on the mesh:
the same mesh always gives the same file.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pipeline.storage import atomic_write_bytes


def ply_bytes(vertices: np.ndarray, faces: np.ndarray, normals: np.ndarray | None = None,
              uvs: np.ndarray | None = None) -> bytes:
    v = np.asarray(vertices, dtype="<f4").reshape(-1, 3)
    f = np.asarray(faces, dtype="<i4").reshape(-1, 3)
    if not np.all(np.isfinite(v)):
        raise ValueError("mesh vertices must be finite")
    if f.size and (f.min() < 0 or f.max() >= len(v)):
        raise ValueError("mesh faces index outside the vertex array")
    fields = [("x", "<f4"), ("y", "<f4"), ("z", "<f4")]
    cols = [v]
    if normals is not None:
        fields += [("nx", "<f4"), ("ny", "<f4"), ("nz", "<f4")]
        cols.append(np.asarray(normals, dtype="<f4").reshape(-1, 3))
    if uvs is not None:
        fields += [("u", "<f4"), ("v", "<f4")]
        cols.append(np.asarray(uvs, dtype="<f4").reshape(-1, 2))
    vert = np.empty(len(v), dtype=fields)
    flat = np.concatenate(cols, axis=1)
    for i, (name, _) in enumerate(fields):
        vert[name] = flat[:, i]
    face = np.empty(len(f), dtype=[("n", "u1"), ("i", "<i4", (3,))])
    face["n"] = 3
    face["i"] = f
    header = ["ply", "format binary_little_endian 1.0", f"element vertex {len(v)}"]
    header += [f"property float {name}" for name, _ in fields]
    header += [f"element face {len(f)}", "property list uchar int vertex_indices", "end_header"]
    return ("\n".join(header) + "\n").encode("ascii") + vert.tobytes() + face.tobytes()


def write_ply(path: str | Path, vertices: np.ndarray, faces: np.ndarray,
              normals: np.ndarray | None = None, uvs: np.ndarray | None = None) -> None:
    atomic_write_bytes(path, ply_bytes(vertices, faces, normals, uvs))
