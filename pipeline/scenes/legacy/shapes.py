"""Legacy shapes -> Mitsuba 3, and the 0.6 crease angle (``maxSmoothAngle``) Mitsuba 3 lacks.

Whether a mesh file stores normals decides what replaces the crease angle, so the mesh files
(serialized, OBJ, PLY) are sniffed for vertex normals.
"""

from __future__ import annotations

import struct
import xml.etree.ElementTree as ET
import zlib
from pathlib import Path

from pipeline.scenes.legacy.elements import _const, _el, _num
from pipeline.scenes.legacy.plugin import _P
from pipeline.scenes.legacy.tables import _ALLOWED


def _mesh_has_normals(path: Path, kind: str, index: int) -> bool | None:
    """Whether a mesh file stores vertex normals (None: cannot tell)."""
    try:
        if kind == "serialized":
            data = path.read_bytes()
            version = struct.unpack("<H", data[2:4])[0]
            count = struct.unpack("<I", data[-4:])[0]
            size, code = (8, "Q") if version >= 4 else (4, "I")
            offsets = struct.unpack(f"<{count}{code}", data[-4 - size * count:-4])
            start = offsets[index] + 4
            head = zlib.decompressobj().decompress(data[start:start + 4096], 4)
            return bool(struct.unpack("<I", head[:4])[0] & 1)
        if kind == "obj":
            with open(path, "rb") as f:
                return any(line.startswith(b"vn ") for line in f)
        if kind == "ply":
            with open(path, "rb") as f:
                for line in f:
                    if line.strip() == b"end_header":
                        return False
                    if line.split()[-1:] == [b"nx"]:
                        return True
    except (OSError, struct.error, zlib.error, IndexError, ValueError):
        return None
    return None


class ShapeHandlers:
    """The ``h_shape_*`` handlers of ``_Translator``."""

    def h_shape_default(self, p: _P) -> ET.Element | None:
        t = p.src_type
        if t not in _ALLOWED["shape"]:
            p.warn(f"shape '{t}' dropped: Mitsuba 3 has no such shape")
            return None
        msa = p.pop_item("maxSmoothAngle")
        if msa is not None:
            angle = _const(msa[1])
            fn = p.find("filename")
            idx = _const(p.find("shapeIndex")[1]) if p.has("shapeIndex") else (0.0,)
            has_n = None
            if fn:
                has_n = _mesh_has_normals(self.resolve(fn[1].get("value", "")), t,
                                          int(idx[0]) if idx else 0)
            a = angle[0] if angle else 0.0
            if has_n:
                p.warn(f"shape '{t}': maxSmoothAngle {_num(a)} dropped (Mitsuba 3 cannot "
                       "re-smooth at a crease angle); the file's own vertex normals are used",
                       msa[2])
            elif p.has("faceNormals"):
                p.warn(f"shape '{t}': maxSmoothAngle {_num(a)} dropped; faceNormals decides",
                       msa[2])
            elif a <= 45.0:
                p.put("face_normals", _el("boolean", value="true"))
                p.warn(f"shape '{t}': maxSmoothAngle {_num(a)} -> face_normals (the file has "
                       "no normals; Mitsuba 3 cannot smooth at a crease angle)", msa[2])
            else:
                p.warn(f"shape '{t}': maxSmoothAngle {_num(a)} dropped: Mitsuba 3 smooths "
                       "across all edges", msa[2])
        return p.build()
