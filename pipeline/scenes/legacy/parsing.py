"""Reading a legacy scene: the root-version sniff, XML parsing with line numbers, ``<include>``
and ``<default>``/``$name`` substitution.

The line numbers (and the file of each included element) let every warning point at the line of
the source it is about.
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from pathlib import Path
from xml.parsers import expat

from pipeline.errors import InputError

_PARAM = re.compile(r"\$([A-Za-z_][A-Za-z0-9_]*)")
_LEGACY_VERSION = re.compile(r"0\.\d+\.\d+$")


class _Stop(Exception):
    pass


def _root_start(path: Path) -> tuple[str, dict[str, str]] | None:
    """The root element's tag and attributes, reading no further than its start tag."""
    parser = expat.ParserCreate()
    found: list[tuple[str, dict[str, str]]] = []

    def start(tag: str, attrs: dict[str, str]) -> None:
        found.append((tag, attrs))
        raise _Stop

    parser.StartElementHandler = start
    try:
        with open(path, "rb") as f:
            while chunk := f.read(1 << 16):
                parser.Parse(chunk, False)
            parser.Parse(b"", True)
    except _Stop:
        pass
    except (OSError, expat.ExpatError):
        return None
    return found[0] if found else None


def is_legacy_xml(path: Path) -> bool:
    """True when ``path`` is an XML file whose root is ``<scene version="0.x.y">``."""
    root = _root_start(Path(path))
    return (root is not None and root[0] == "scene"
            and bool(_LEGACY_VERSION.match(root[1].get("version", "").strip())))


def _parse(path: Path, label: str) -> tuple[ET.Element, dict[ET.Element, int]]:
    """Parse ``path`` into elements, recording each element's line number."""
    try:
        data = path.read_bytes()
    except OSError as e:
        raise InputError(f"{label}: cannot read the scene file: {e.strerror or e}") from None
    parser = expat.ParserCreate()
    lines: dict[ET.Element, int] = {}
    stack: list[ET.Element] = []
    roots: list[ET.Element] = []

    def start(tag: str, attrs: dict[str, str]) -> None:
        e = ET.Element(tag, attrs)
        lines[e] = parser.CurrentLineNumber
        if stack:
            stack[-1].append(e)
        else:
            roots.append(e)
        stack.append(e)

    def end(tag: str) -> None:
        stack.pop()

    parser.StartElementHandler = start
    parser.EndElementHandler = end
    try:
        parser.Parse(data, True)
    except expat.ExpatError as e:
        raise InputError(f"{label}:{e.lineno}: XML syntax error: "
                         f"{expat.ErrorString(e.code)} (column {e.offset + 1})") from None
    return roots[0], lines


class ParsingMixin:
    """Includes and parameters of ``_Translator``: applied to the parsed tree before any
    element is translated."""

    def inline_includes(self, el: ET.Element, file: Path, seen: set[Path]) -> None:
        for i, child in enumerate(list(el)):
            if child.tag != "include":
                self.inline_includes(child, file, seen)
                continue
            name = child.get("filename", "")
            target = self.resolve(name)
            el.remove(child)
            if target in seen or not target.exists():
                why = "includes itself" if target in seen else "not found"
                self.warn(child, f"<include filename=\"{name}\"> dropped: {why}")
                continue
            sub, lines = _parse(target, str(target))
            self.lines.update(lines)
            for e in sub.iter():
                self.files[e] = target.name
            self.inline_includes(sub, target, seen | {target})
            for j, grand in enumerate(list(sub)):
                el.insert(i + j, grand)

    def substitute(self, root: ET.Element) -> None:
        for d in root.iter("default"):
            if "name" in d.attrib:
                self.params.setdefault(d.get("name", ""), d.get("value", ""))
        for e in root.iter():
            for k, v in list(e.attrib.items()):
                if "$" not in v:
                    continue

                def sub(m: re.Match, e: ET.Element = e) -> str:
                    if m.group(1) in self.params:
                        return self.params[m.group(1)]
                    self.warn(e, f"${m.group(1)} has no <default>: left unresolved (pass it to "
                                 "mitsuba.load_file as a keyword argument)")
                    return m.group(0)

                e.set(k, _PARAM.sub(sub, v))
