"""Legacy textures -> Mitsuba 3: bitmap options, uv offsets and scales, constants.

A missing bitmap file is an InputError unless the caller asked for grey stand-ins; textures
Mitsuba 3 lacks become constants so that references to them still resolve.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

from pipeline.errors import InputError
from pipeline.scenes.legacy.elements import _const, _el, _num, _rgb
from pipeline.scenes.legacy.plugin import _P
from pipeline.scenes.legacy.tables import _ALLOWED


class TextureHandlers:
    """The ``h_texture_*`` handlers of ``_Translator`` and their helpers."""

    def h_texture_default(self, p: _P) -> ET.Element:
        t = p.src_type
        if t in _ALLOWED["texture"]:
            self.uv(p)
            return p.build()
        if t == "vertexcolors":
            p.type = "mesh_attribute"
            p.put("name", _el("string", value="vertex_color"))
            p.warn("texture 'vertexcolors' -> 'mesh_attribute' vertex_color")
            return p.build()
        if t == "gridtexture":
            c0 = p.pop("color0")
            p.warn("texture 'gridtexture' has no Mitsuba 3 equivalent: its background colour "
                   "color0 is used")
            return self.constant(p, _const(c0) or (0.2, 0.2, 0.2))
        p.warn(f"texture '{t}' has no Mitsuba 3 equivalent: uniform grey 0.5 used")
        return self.constant(p, (0.5, 0.5, 0.5))

    def constant(self, p: _P, c: tuple[float, float, float]) -> ET.Element:
        """A constant in place of the texture ``p``: an rgb property, or a texture with p's id."""
        if not p.id:
            return _rgb(None, c)
        out = ET.Element("texture", {"type": "srgb"})
        out.append(_rgb("color", c))
        return out

    def uv(self, p: _P) -> None:
        offs = [p.number(n, 0.0) or 0.0 for n in ("uoffset", "voffset")]
        scales = [p.number(n, 1.0) for n in ("uscale", "vscale")]
        scales = [1.0 if s is None else s for s in scales]
        if offs != [0.0, 0.0] or scales != [1.0, 1.0]:
            t = ET.Element("transform")
            t.append(ET.Element("scale", {"x": _num(scales[0]), "y": _num(scales[1])}))
            t.append(ET.Element("translate", {"x": _num(offs[0]), "y": _num(offs[1])}))
            p.put("to_uv", t)

    def h_texture_bitmap(self, p: _P) -> ET.Element:
        fn = p.find("filename")
        name = fn[1].get("value", "") if fn else ""
        if not fn or not self.resolve(name).exists():
            what = f"'{name}' not found" if fn else "no filename"
            if self.missing_textures == "error":
                raise InputError(f"{self.where(p.el)}: texture 'bitmap': file {what} (import "
                                 "with --allow-missing-textures to use a uniform grey)")
            grey = 1.0 if p.el.get("name") == "opacity" else 0.5
            p.warn(f"texture 'bitmap': {what}: replaced by a uniform {grey}")
            return self.constant(p, (grey, grey, grey))
        gamma = p.pop_item("gamma")
        if gamma is not None:
            g = _const(gamma[1])
            ext = Path(name).suffix.lower()
            hdr = ext in (".exr", ".hdr", ".pfm", ".rgbe")
            if g is None:
                p.warn("bitmap: gamma is not a number: dropped", gamma[2])
            elif g[0] == 1.0:
                p.put("raw", _el("boolean", value="true"))
            elif hdr:
                p.warn(f"bitmap: gamma {_num(g[0])} on a linear {ext} image dropped (Mitsuba 3 "
                       "always reads it as linear)", gamma[2])
            elif g[0] == -1.0:
                pass  # sRGB: what Mitsuba 3 does for 8-bit images
            elif abs(g[0] - 1.0) < abs(g[0] - 2.2):
                p.put("raw", _el("boolean", value="true"))
                p.warn(f"bitmap: gamma {_num(g[0])} -> linear (raw true), the nearest Mitsuba 3 "
                       "offers", gamma[2])
            else:
                p.warn(f"bitmap: gamma {_num(g[0])} -> the sRGB curve (raw false), the nearest "
                       "Mitsuba 3 offers", gamma[2])
        ft = p.find("filterType")
        if ft:
            v = ft[1].get("value", "").lower()
            if v != "nearest":
                p.warn(f"bitmap: filterType '{v}' -> 'bilinear' (Mitsuba 3 has no mipmapping)",
                       ft[2])
                ft[1].set("value", "bilinear")
        modes = [p.pop_item(n) for n in ("wrapMode", "wrapModeU", "wrapModeV")]
        modes = [m for m in modes if m is not None]
        if modes:
            values = [m[1].get("value", "repeat").lower() for m in modes]
            v = values[0]
            if len(set(values)) > 1:
                p.warn(f"bitmap: wrap modes {values} differ per axis; '{v}' used for both",
                       modes[0][2])
            if v not in ("repeat", "mirror", "clamp"):
                p.warn(f"bitmap: wrapMode '{v}' -> 'clamp'", modes[0][2])
                v = "clamp"
            p.put("wrap_mode", _el("string", value=v))
        self.uv(p)
        return p.build()

    def h_texture_checkerboard(self, p: _P) -> ET.Element:
        self.uv(p)
        return p.build()

    def h_texture_scale(self, p: _P) -> ET.Element:
        s = p.pop("scale")
        nested = [i for i in p.items if i[1].tag in ("texture", "rgb", "spectrum", "ref")]
        sc = _const(s) if s is not None else (1.0, 1.0, 1.0)
        inner = nested[0][1] if nested else None
        ci = _const(inner)
        if inner is not None and ci is not None and sc is not None:
            p.warn("texture 'scale' folded into its constant")
            return self.constant(p, tuple(a * b for a, b in zip(ci, sc, strict=True)))
        if inner is None:
            p.warn("texture 'scale' without a nested texture: uniform grey 0.5 used")
            return self.constant(p, (0.5, 0.5, 0.5))
        p.warn(f"texture 'scale' has no Mitsuba 3 equivalent: its nested texture is used "
               f"unscaled (scale {s.get('value') if s is not None else '?'} dropped)")
        inner.attrib.pop("name", None)
        return self.unwrap(p, inner)
