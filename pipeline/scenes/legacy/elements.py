"""Small helpers on ElementTree elements shared by every handler of the legacy translator.

Numbers as written in XML, new property elements, the constant value of a translated property
(``_const``: many 0.6 -> 3 rules apply only when a value is a constant) and copies under a new name.
"""

from __future__ import annotations

import copy
import re
import xml.etree.ElementTree as ET

from pipeline.scenes.legacy.tables import _IOR

_NUM_SPLIT = re.compile(r"[,\s]+")


def _num(v: float) -> str:
    return f"{v:.6g}"


def _floats(text: str) -> list[float] | None:
    try:
        return [float(x) for x in _NUM_SPLIT.split(text.strip()) if x]
    except ValueError:
        return None


def _el(tag: str, name: str | None = None, **attrs: str) -> ET.Element:
    e = ET.Element(tag)
    if name is not None:
        e.set("name", name)
    for k, v in attrs.items():
        e.set(k.rstrip("_"), v)
    return e


def _rgb(name: str | None, c: tuple[float, float, float] | list[float]) -> ET.Element:
    return _el("rgb", name, value=", ".join(_num(x) for x in c))


def _const(e: ET.Element | None) -> tuple[float, float, float] | None:
    """The constant colour of a translated property element, None if it is not constant."""
    if e is None or e.tag not in ("rgb", "spectrum", "float", "integer"):
        return None
    v = _floats(e.get("value", ""))
    if not v or (e.tag == "spectrum" and ":" in e.get("value", "")):
        return None
    if len(v) == 1:
        return (v[0], v[0], v[0])
    return (v[0], v[1], v[2]) if len(v) == 3 else None


def _ior(e: ET.Element | None, default: float) -> float | None:
    if e is None:
        return default
    v = e.get("value", "")
    if e.tag == "string" and v.strip().lower() in _IOR:
        return _IOR[v.strip().lower()]
    f = _floats(v)
    return f[0] if f and len(f) == 1 else None


def _first(*items: ET.Element | None) -> ET.Element | None:
    """The first item that is not None (elements without children are falsy: no ``or``)."""
    return next((i for i in items if i is not None), None)


def _renamed(e: ET.Element, name: str) -> ET.Element:
    """A copy of ``e`` called ``name`` (the name written first, as Mitsuba files do)."""
    out = ET.Element(e.tag, {"name": name} | {k: v for k, v in e.attrib.items() if k != "name"})
    out.extend(copy.deepcopy(list(e)))
    return out
