"""Legacy participating media, phase functions and volumes -> Mitsuba 3.

``sigmaA``/``sigmaS`` become ``sigma_t``/``albedo``; phase functions Mitsuba 3 lacks become
isotropic.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

from pipeline.scenes.legacy.elements import _const, _rgb
from pipeline.scenes.legacy.plugin import _P
from pipeline.scenes.legacy.tables import _ALLOWED


class MediumHandlers:
    """The ``h_medium_*``, ``h_phase_*`` and ``h_volume_*`` handlers of ``_Translator``."""

    def h_medium_default(self, p: _P) -> ET.Element | None:
        t = p.src_type
        if t not in _ALLOWED["medium"]:
            p.warn(f"medium '{t}' dropped: Mitsuba 3 has no such medium")
            return None
        mat = p.pop_item("material")
        if mat is not None:
            p.warn(f"medium: material preset '{mat[1].get('value')}' dropped (Mitsuba 3 has no "
                   "presets)", mat[2])
        if p.has("density"):
            item = p.find("density")
            item[0] = "sigma_t"
        a, s = p.find("sigmaA"), p.find("sigmaS")
        if a or s:
            ca = _const(a[1]) if a else (0.0, 0.0, 0.0)
            cs = _const(s[1]) if s else (0.0, 0.0, 0.0)
            p.pop("sigmaA")
            p.pop("sigmaS")
            if ca is not None and cs is not None:
                st = [x + y for x, y in zip(ca, cs, strict=True)]
                al = [y / x if x > 0 else 0.0 for x, y in zip(st, cs, strict=True)]
                p.put("sigma_t", _rgb(None, st))
                p.put("albedo", _rgb(None, al))
            else:
                p.warn("medium: textured sigmaA/sigmaS cannot become sigma_t/albedo: dropped")
        if p.has("sigmaT"):
            p.find("sigmaT")[0] = "sigma_t"
        return p.build()

    def h_phase_default(self, p: _P) -> ET.Element:
        if p.src_type not in _ALLOWED["phase"]:
            p.type = "isotropic"
            p.warn(f"phase '{p.src_type}' -> 'isotropic'")
        return p.build()

    def h_volume_default(self, p: _P) -> ET.Element | None:
        if p.src_type not in _ALLOWED["volume"]:
            p.warn(f"volume '{p.src_type}' dropped: Mitsuba 3 has no such volume")
            return None
        return p.build()
