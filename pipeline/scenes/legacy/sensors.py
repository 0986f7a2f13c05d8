"""Legacy integrators, sensors, films, samplers and reconstruction filters -> Mitsuba 3.

Integrators Mitsuba 3 lacks become ``path`` (``volpath`` with media), keeping ``max_depth``;
cameras, films and samplers map to their nearest Mitsuba 3 plugin.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

from pipeline.scenes.legacy.plugin import _P
from pipeline.scenes.legacy.tables import _ALLOWED

_PATH_INTEGRATORS = {"path", "volpath", "direct", "ptracer"}
_VOLUMETRIC = {"volpath", "volpath_simple", "bdpt", "mlt", "pssmlt", "erpt", "photonmapper",
               "ppm", "sppm"}


class SensorHandlers:
    """The ``h_integrator_*``, ``h_sensor_*``, ``h_film_*``, ``h_sampler_*`` and ``h_rfilter_*``
    handlers of ``_Translator``."""

    def h_integrator_default(self, p: _P) -> ET.Element:
        t = p.src_type
        if t in _PATH_INTEGRATORS:
            return p.build()
        if t == "volpath_simple":
            p.type = "volpath"
            p.warn("integrator 'volpath_simple' -> 'volpath' (full volumetric path tracer)")
            return p.build()
        nested = p.unnamed("integrator")
        if t in ("irrcache", "adaptive", "multichannel") and nested:
            p.warn(f"integrator '{t}' has no Mitsuba 3 equivalent: its nested integrator "
                   f"'{nested[0].get('type')}' is used" +
                   (" (the others are dropped)" if len(nested) > 1 else ""))
            for _name, _child, src in [i for i in p.items if i[0] is not None]:
                p.warn(f"integrator '{t}': <{src.tag} name=\"{_name}\"> dropped with it", src)
            return nested[0]
        p.type = "volpath" if (self.has_media and t in _VOLUMETRIC) else "path"
        depth = p.find("maxDepth")
        kept = f"max_depth {depth[1].get('value')} kept" if depth else "default max_depth"
        p.warn(f"integrator '{t}' has no Mitsuba 3 equivalent: '{p.type}' used ({kept})")
        for item in list(p.items):
            if item[0] is None and item[1].tag == "integrator":
                p.items.remove(item)
                p.warn(f"nested integrator '{item[1].get('type')}' dropped", item[2])
        return p.build()

    def h_sensor_default(self, p: _P) -> ET.Element | None:
        t = p.src_type
        if t in _ALLOWED["sensor"]:
            if t == "thinlens" and not p.has("apertureRadius"):
                p.type = "perspective"
                p.warn("thinlens without apertureRadius -> 'perspective' (a pinhole)")
            return p.build()
        if t == "telecentric":
            p.type = "orthographic"
            p.warn("sensor 'telecentric' -> 'orthographic' (its aperture and focus are dropped)")
            return p.build()
        if t == "perspective_rdist":
            p.type = "perspective"
            p.warn("sensor 'perspective_rdist' -> 'perspective' (lens distortion dropped)")
            return p.build()
        p.warn(f"sensor '{t}' dropped: Mitsuba 3 has no such sensor (its film and sampler go "
               "with it)")
        return None

    def h_film_default(self, p: _P) -> ET.Element:
        t = p.src_type
        if t != "hdrfilm":
            p.type = "hdrfilm"
            p.warn(f"film '{t}' -> 'hdrfilm' (tone mapping and LDR output are not translated)")
        fmt = p.find("fileFormat")
        if fmt and fmt[1].get("value", "").lower() not in ("openexr", "exr", "rgbe", "pfm"):
            p.items.remove(fmt)
            p.warn(f"film: fileFormat '{fmt[1].get('value')}' dropped (hdrfilm writes OpenEXR)",
                   fmt[2])
        pix = p.find("pixelFormat")
        if pix:
            v = pix[1].get("value", "")
            mapping = {"luminanceAlpha": "luminance_alpha", "spectrum": "rgb",
                       "spectrumAlpha": "rgba", "xyzAlpha": "xyza"}
            if v in mapping:
                if v.startswith("spectrum"):
                    p.warn(f"film: pixelFormat '{v}' -> '{mapping[v]}'", pix[2])
                pix[1].set("value", mapping[v])
        return p.build()

    def h_sampler_default(self, p: _P) -> ET.Element:
        t = p.src_type
        if t in _ALLOWED["sampler"]:
            return p.build()
        p.type = "ldsampler" if t in ("halton", "hammersley", "sobol") else "independent"
        p.warn(f"sampler '{t}' -> '{p.type}'")
        return p.build()

    def h_rfilter_default(self, p: _P) -> ET.Element | None:
        if p.src_type in _ALLOWED["rfilter"]:
            return p.build()
        p.warn(f"rfilter '{p.src_type}' dropped: Mitsuba 3's default (gaussian) is used")
        return None
