"""Legacy emitters -> Mitsuba 3, with the 0.6 sun and sky models mapped onto Mitsuba 3's sunsky.

The sunsky frame change (0.6 is y-up, Mitsuba 3 z-up) is composed into ``to_world`` so that the
sun lands where 0.6 put it.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

from pipeline.scenes.legacy.elements import _const, _el, _num
from pipeline.scenes.legacy.plugin import _P
from pipeline.scenes.legacy.tables import _ALLOWED

# 0.6 sunsky local frame is y-up (azimuth from -z towards +x), Mitsuba 3's is z-up (azimuth
# from -x towards -y): this matrix maps Mitsuba 3 local directions onto 0.6 local directions.
_SKY_FRAME = "0 -1 0 0 0 0 1 0 1 0 0 0 0 0 0 1"
_SUN_APERTURE_06 = 0.5358  # 0.6 apparent sun diameter in degrees


class EmitterHandlers:
    """The ``h_emitter_*`` handlers of ``_Translator``."""

    def h_emitter_default(self, p: _P) -> ET.Element | None:
        t = p.src_type
        if t in _ALLOWED["emitter"] and t != "sunsky":
            return p.build()
        p.warn(f"emitter '{t}' dropped: Mitsuba 3 has no such emitter")
        return None

    def h_emitter_sunsky(self, p: _P) -> ET.Element:
        t = p.src_type
        p.type = "sunsky"
        scale = p.number("scale", None)
        if t == "sunsky":
            sun_scale, sky_scale = p.number("sunScale", scale), p.number("skyScale", scale)
        else:
            sun_scale, sky_scale = (scale, 0.0) if t == "sun" else (0.0, scale)
        if sun_scale is not None:
            p.put("sun_scale", _el("float", value=_num(sun_scale)))
        if sky_scale is not None:
            p.put("sky_scale", _el("float", value=_num(sky_scale)))
        notes = []
        turb = p.find("turbidity")
        if turb:
            c = _const(turb[1])
            if c is not None and not 1.0 <= c[0] <= 10.0:
                v = min(max(c[0], 1.0), 10.0)
                p.warn(f"{t}: turbidity {_num(c[0])} clamped to {_num(v)} (Mitsuba 3 range)",
                       turb[2])
                turb[1] = _el("float", value=_num(v))
        if not p.has("albedo") and t != "sun":
            p.put("albedo", _el("float", value="0.15"))  # 0.6 default (Mitsuba 3: 0.3)
        if t != "sky":
            rs = p.number("sunRadiusScale", None)
            if rs is not None:
                aperture = _SUN_APERTURE_06 * rs
                if rs <= 0.0:
                    aperture = 0.01
                    p.warn(f"{t}: sunRadiusScale 0 (a directional sun) -> sun_aperture 0.01 "
                           "degrees (Mitsuba 3 needs a disc)")
                p.put("sun_aperture", _el("float", value=_num(aperture)))
                notes.append(f"sunRadiusScale {_num(rs)} -> sun_aperture {_num(aperture)} deg")
        for n in ("stretch", "resolution", "extend"):
            item = p.pop_item(n)
            if item is not None:
                p.warn(f"{t}: '{n}' ({item[1].get('value')}) dropped: Mitsuba 3's sunsky is "
                       "analytic and has no such option", item[2])
        # compose the frame change with the 0.6 toWorld
        tw = p.pop_item("toWorld")
        frame = ET.Element("transform")
        frame.append(ET.Element("matrix", {"value": _SKY_FRAME}))
        if tw is not None:
            for op in tw[1]:
                frame.append(op)
        p.put("to_world", frame)
        what = {"sun": "the sun alone (sky_scale 0)", "sky": "the sky alone (sun_scale 0)",
                "sunsky": "sun and sky"}[t]
        p.warn(f"emitter '{t}' -> Mitsuba 3 'sunsky' with {what}: Hosek-Wilkie sun and sky "
               "(0.6: Hosek-Wilkie sky, Preetham sun), so brightness and colour differ"
               + (f"; {'; '.join(notes)}" if notes else ""))
        return p.build()

    h_emitter_sun = h_emitter_sunsky
    h_emitter_sky = h_emitter_sunsky
