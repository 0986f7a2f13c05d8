"""Typed properties of a legacy scene: numbers, strings, colours, spectra, points, transforms.

Each ``<integer>``/``<rgb>``/``<spectrum>``/``<transform>``/... becomes its Mitsuba 3 form:
sRGB and ``#rrggbb`` colours are linearised, blackbodies become rgb (the rgb variants cannot
evaluate them), references to dropped objects are dropped.
"""

from __future__ import annotations

import math
import re
import xml.etree.ElementTree as ET

from pipeline.scenes.legacy.elements import _NUM_SPLIT, _el, _floats, _num, _rgb


def _srgb_to_linear(c: float) -> float:
    return c / 12.92 if c <= 0.04045 else ((c + 0.055) / 1.055) ** 2.4


def _blackbody_rgb(temperature: float, scale: float) -> tuple[float, float, float]:
    """Linear sRGB of a blackbody's spectral radiance (W/(m^2 sr nm)) as 0.6's RGB mode made it:
    XYZ = integral(S * cmf) / integral(ybar), with the Wyman-Sloan-Shirley (2013) CIE fit."""
    def g(lam: float, mu: float, s1: float, s2: float) -> float:
        t = (lam - mu) / (s1 if lam < mu else s2)
        return math.exp(-0.5 * t * t)

    h, c, k = 6.62607015e-34, 2.99792458e8, 1.380649e-23
    xyz, ysum = [0.0, 0.0, 0.0], 0.0
    for lam in range(360, 831):
        xb = 1.056 * g(lam, 599.8, 37.9, 31.0) + 0.362 * g(lam, 442.0, 16.0, 26.7) \
            - 0.065 * g(lam, 501.1, 20.4, 26.2)
        yb = 0.821 * g(lam, 568.8, 46.9, 40.5) + 0.286 * g(lam, 530.9, 16.3, 31.1)
        zb = 1.217 * g(lam, 437.0, 11.8, 36.0) + 0.681 * g(lam, 459.0, 26.0, 13.8)
        m = lam * 1e-9
        arg = h * c / (m * k * max(temperature, 1.0))
        s = 0.0 if arg > 700 else 2 * h * c * c / m ** 5 / math.expm1(arg) * 1e-9
        xyz[0] += s * xb
        xyz[1] += s * yb
        xyz[2] += s * zb
        ysum += yb
    x, y, z = (scale * v / ysum for v in xyz)
    return (3.2404542 * x - 1.5371385 * y - 0.4985314 * z,
            -0.9692660 * x + 1.8760108 * y + 0.0415560 * z,
            0.0556434 * x - 0.2040259 * y + 1.0572252 * z)


class PropertyMixin:
    """Property translation of ``_Translator``."""

    def prop(self, el: ET.Element) -> ET.Element | None:
        tag, name = el.tag, el.get("name")
        if tag in ("integer", "float", "boolean", "string"):
            self.extra_attrs(el, {"name", "value"})
            if "value" not in el.attrib:
                self.warn(el, f"<{tag} name=\"{name}\"> without a value dropped")
                return None
            value = el.get("value", "")
            if tag == "boolean":
                value = value.strip().lower()
            return _el(tag, name, value=value)
        if tag in ("rgb", "srgb"):
            return self.color(el)
        if tag == "spectrum":
            return self.spectrum(el)
        if tag == "blackbody":
            self.extra_attrs(el, {"name", "temperature", "scale"})
            t = _floats(el.get("temperature", "").strip().rstrip("kK"))
            s = _floats(el.get("scale", "1"))
            if not t or not s:
                self.warn(el, f"<blackbody name=\"{name}\"> has no valid temperature: dropped")
                return None
            c = _blackbody_rgb(t[0], s[0])
            self.warn(el, f"<blackbody temperature=\"{el.get('temperature')}\"> converted to "
                          f"linear rgb ({', '.join(_num(x) for x in c)}): Mitsuba 3 rgb variants "
                          "cannot evaluate blackbody spectra")
            return _rgb(name, c)
        if tag in ("point", "vector"):
            self.extra_attrs(el, {"name", "x", "y", "z", "value"})
            if "value" in el.attrib:
                tokens = [t for t in _NUM_SPLIT.split(el.get("value", "").strip()) if t]
                tokens = tokens * 3 if len(tokens) == 1 else tokens
            else:  # Mitsuba 3 needs all of x, y and z (0.6: missing ones are 0)
                tokens = [el.get(k, "0").strip() or "0" for k in "xyz"]
            if len(tokens) != 3 or _floats(" ".join(tokens)) is None:
                self.warn(el, f"<{tag} name=\"{name}\"> needs 3 numbers: dropped")
                return None
            return _el(tag, name, x=tokens[0], y=tokens[1], z=tokens[2])
        if tag == "transform":
            return self.transform(el)
        if tag == "animation":
            frames = [c for c in el if c.tag == "transform"]
            if not frames:
                self.warn(el, f"<animation name=\"{name}\"> without keyframes dropped")
                return None
            self.warn(el, f"<animation name=\"{name}\">: Mitsuba 3 has no animated transforms; "
                          "the first keyframe is used")
            frames[0].set("name", name or "")
            return self.transform(frames[0], ignore={"time"})
        if tag == "ref":
            self.extra_attrs(el, {"name", "id"})
            rid = el.get("id", "")
            if rid in self.dropped:
                self.warn(el, f"<ref id=\"{rid}\"> dropped: it refers to an object that was "
                              "dropped")
                return None
            if rid not in self.defined:
                self.warn(el, f"<ref id=\"{rid}\"> refers to an unknown id (kept)")
            return _el("ref", name, id=rid)
        return None

    def color(self, el: ET.Element) -> ET.Element | None:
        name, raw = el.get("name"), el.get("value", "").strip()
        self.extra_attrs(el, {"name", "value"})
        if raw.startswith("#") and len(raw) == 7:
            try:
                c = [_srgb_to_linear(int(raw[i:i + 2], 16) / 255.0) for i in (1, 3, 5)]
            except ValueError:
                c = None
        else:
            v = _floats(raw)
            c = None if not v or len(v) not in (1, 3) else (v * 3 if len(v) == 1 else v)
            if c is not None and el.tag == "rgb":  # keep the numbers as written
                tokens = [t for t in _NUM_SPLIT.split(raw) if t]
                return _el("rgb", name, value=", ".join(tokens * (3 if len(tokens) == 1 else 1)))
            if c is not None:
                c = [_srgb_to_linear(x) for x in c]
        if c is None:
            self.warn(el, f"<{el.tag} name=\"{name}\" value=\"{raw}\"> is not a colour: dropped")
            return None
        return _rgb(name, c)

    def spectrum(self, el: ET.Element) -> ET.Element | None:
        name = el.get("name")
        self.extra_attrs(el, {"name", "value", "filename"})
        if "filename" in el.attrib:
            self.asset(el.get("filename", ""), el)
            return _el("spectrum", name, filename=el.get("filename", ""))
        raw = el.get("value", "").strip()
        if ":" in raw:
            pairs = [p.split(":") for p in re.split(r"\s*,\s*|\s+(?=\d)", raw) if p]
            try:
                vals = [(float(a), float(b)) for a, b in pairs]
            except ValueError:
                vals = []
            if not vals:
                self.warn(el, f"<spectrum name=\"{name}\" value=\"{raw}\"> unreadable: dropped")
                return None
            return _el("spectrum", name,
                       value=", ".join(f"{_num(a)}:{_num(b)}" for a, b in vals))
        v = _floats(raw)
        if not v:
            self.warn(el, f"<spectrum name=\"{name}\" value=\"{raw}\"> unreadable: dropped")
            return None
        if len(v) == 1:
            return _el("spectrum", name, value=raw.strip(", "))
        if len(v) == 3:
            self.warn(el, f"<spectrum name=\"{name}\"> with 3 values read as linear rgb "
                          "(what a 3-sample Mitsuba 0.6 build stored)")
            return _rgb(name, v)
        avg = sum(v) / len(v)
        self.warn(el, f"<spectrum name=\"{name}\"> with {len(v)} values but no wavelengths: "
                      f"replaced by their mean {_num(avg)}")
        return _el("spectrum", name, value=_num(avg))

    def transform(self, el: ET.Element, ignore: set[str] | None = None) -> ET.Element:
        self.extra_attrs(el, {"name"} | (ignore or set()))
        out = _el("transform", el.get("name"))
        ops = {"translate": {"x", "y", "z", "value"}, "rotate": {"x", "y", "z", "angle", "value"},
               "scale": {"x", "y", "z", "value"}, "matrix": {"value"},
               "lookat": {"origin", "target", "up"}}
        for op in el:
            if op.tag not in ops:
                self.warn(op, f"transform operation <{op.tag}> dropped: Mitsuba 3 has no such "
                              "operation")
                continue
            self.extra_attrs(op, ops[op.tag])
            if op.tag == "matrix":
                v = _floats(op.get("value", ""))
                if not v or len(v) not in (9, 16):
                    self.warn(op, "<matrix> needs 9 or 16 numbers: dropped")
                    continue
            if op.tag == "lookat" and ("origin" not in op.attrib or "target" not in op.attrib):
                self.warn(op, "<lookat> needs origin and target: dropped")
                continue
            out.append(ET.Element(op.tag, {k: v for k, v in op.attrib.items() if k in ops[op.tag]}))
        return out
