"""One 0.6 plugin while it is translated: its translated children, looked up by their 0.6 names.

The handlers pop, rename and add children; ``_P.build`` then checks what is left against the
Mitsuba 3 plugin's parameters (``tables._ALLOWED``) and warns about everything it drops.
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from typing import Protocol

from pipeline.scenes.legacy.elements import _const, _renamed
from pipeline.scenes.legacy.tables import _ALIASES, _ALLOWED, _RENAME, _SPECIAL_NAMES


class Translator(Protocol):
    """What ``_P`` needs of the translator (``translator._Translator``)."""

    def node(self, el: ET.Element) -> list[ET.Element]: ...
    def kind(self, e: ET.Element) -> str: ...
    def warn(self, el: ET.Element, msg: str) -> None: ...
    def asset(self, name: str, src: ET.Element) -> None: ...


def _snake(name: str) -> str:
    if name in _SPECIAL_NAMES:
        return _SPECIAL_NAMES[name]
    if not re.search(r"[a-z0-9][A-Z]", name):
        return name
    return re.sub(r"(?<=[a-z0-9])([A-Z]+)", lambda m: "_" + m.group(1).lower(), name)


class _P:
    """A 0.6 plugin being translated: its translated children, looked up by 0.6 name."""

    def __init__(self, tr: Translator, el: ET.Element):
        self.tr, self.el = tr, el
        self.tag = _ALIASES.get(el.tag, el.tag)
        self.src_type = el.get("type", "")
        self.type = self.src_type
        self.id = el.get("id")
        # [0.6 name or None, translated element, source element or None]
        self.items: list[list] = []
        for child in el:
            for out in tr.node(child):
                self.items.append([child.get("name"), out, child])

    def label(self) -> str:
        return f"{self.tag} '{self.src_type}'" + (f" (id '{self.id}')" if self.id else "")

    def warn(self, msg: str, src: ET.Element | None = None) -> None:
        self.tr.warn(src if src is not None else self.el, msg)

    def find(self, name: str) -> list | None:
        for item in self.items:
            if item[0] == name:
                return item
        return None

    def pop(self, name: str) -> ET.Element | None:
        item = self.find(name)
        if item is None:
            return None
        self.items.remove(item)
        return item[1]

    def pop_item(self, name: str) -> list | None:
        item = self.find(name)
        if item is not None:
            self.items.remove(item)
        return item

    def has(self, name: str) -> bool:
        return self.find(name) is not None

    def line_of(self, name: str) -> ET.Element:
        item = self.find(name)
        return item[2] if item is not None and item[2] is not None else self.el

    def put(self, name: str, out: ET.Element) -> None:
        """Add a property that is already in Mitsuba 3 form (its name is final)."""
        self.items.append([None, _renamed(out, name), None])

    def add(self, out: ET.Element) -> None:
        self.items.append([None, out, None])

    def unnamed(self, tag: str | None = None) -> list[ET.Element]:
        return [i[1] for i in self.items
                if i[0] is None and "name" not in i[1].attrib and (tag is None or
                                                                    self.tr.kind(i[1]) == tag)]

    def number(self, name: str, default: float | None) -> float | None:
        """Pop a constant number (None: absent and no default, or not a constant: warned)."""
        item = self.pop_item(name)
        if item is None:
            return default
        c = _const(item[1])
        if c is None or len(set(c)) != 1:
            self.warn(f"{self.label()}: '{name}' must be a constant number here; "
                      f"{default if default is not None else 'the default'} used", item[2])
            return default
        return c[0]

    def build(self) -> ET.Element:
        allowed = _ALLOWED[self.tag][self.type]
        nest = _nestable(self.tag, self.type)
        renames = _RENAME.get(self.type, {})
        out = ET.Element(self.tag, {"type": self.type})
        if self.id:
            out.set("id", self.id)
        what = self.label() if self.type == self.src_type else f"{self.label()} -> '{self.type}'"
        for name, child, src in self.items:
            kind = self.tr.kind(child)
            if name is None and "name" not in child.attrib:
                if kind in nest or kind == "ref":
                    out.append(child)
                else:
                    self.warn(f"{what}: nested <{child.tag} type=\"{child.get('type')}\"> "
                              f"dropped: Mitsuba 3 '{self.type}' takes no nested {kind}", src)
                continue
            if name is None:  # added by a handler, already in Mitsuba 3 form
                out.append(child)
                continue
            new = renames.get(name, _snake(name))
            if new not in allowed and kind not in nest:
                value = child.get("value")
                shown = f" (= {value})" if value is not None and len(value) < 40 else ""
                self.warn(f"{what}: <{src.tag if src is not None else child.tag} "
                          f"name=\"{name}\">{shown} dropped: Mitsuba 3 '{self.type}' has no "
                          "such parameter", src)
                continue
            child.set("name", new)
            if new == "filename" and child.tag == "string":
                where = src if src is not None else self.el
                if "\\" in child.get("value", ""):
                    fixed = child.get("value", "").replace("\\", "/")
                    self.warn(f"file name '{child.get('value')}' written as '{fixed}'", where)
                    child.set("value", fixed)
                self.tr.asset(child.get("value", ""), where)
            out.append(child)
        return out


def _nestable(tag: str, type_: str) -> set[str]:
    """Kinds of objects the Mitsuba 3 plugin takes as nested, unnamed children."""
    if tag == "shape":
        return {"shape"} if type_ in ("shapegroup", "instance") else \
            {"bsdf", "emitter", "sensor", "medium"}
    if tag == "bsdf":
        return {"bsdf", "texture"} if type_ in ("bumpmap", "normalmap") else \
            {"bsdf"} if type_ in ("twosided", "mask", "blendbsdf") else set()
    return {"sensor": {"film", "sampler"}, "film": {"rfilter"}, "medium": {"phase"}}.get(tag, set())
