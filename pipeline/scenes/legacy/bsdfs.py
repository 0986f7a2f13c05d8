"""Legacy BSDFs -> Mitsuba 3: rough variants, Ward/Phong lobes, coatings, mixtures, conductors.

Models Mitsuba 3 lacks are rebuilt from the ones it has (a diffuse + Beckmann sum for Ward and
Phong, a plastic or a Fresnel-weighted blend for coatings), keeping what is measurable about
them (lobe albedos, the normal-incidence reflectance) and warning about the rest.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET

from pipeline.scenes.legacy.elements import _const, _el, _first, _floats, _ior, _num, _renamed, _rgb
from pipeline.scenes.legacy.plugin import _P
from pipeline.scenes.legacy.tables import _ALLOWED, _IOR

# Conductor presets Mitsuba 3.9.1 knows (0.6 had the same list, plus W_palik).
_MATERIALS = frozenset(
    "a-C Ag Al AlAs AlAs_palik AlSb AlSb_palik Au Be Cr CsI Cu Cu_palik Cu2O Cu2O_palik CuO "
    "CuO_palik d-C d-C_palik Hg Hg_palik HgTe HgTe_palik Ir Ir_palik K K_palik Li Li_palik MgO "
    "MgO_palik Mo Mo_palik Na_palik Nb Nb_palik Ni_palik Rh Rh_palik Se Se_palik SiC SiC_palik "
    "SnTe SnTe_palik Ta Ta_palik Te Te_palik ThF4 ThF4_palik TiC TiC_palik TiN TiN_palik TiO2 "
    "TiO2_palik VC VC_palik V_palik VN VN_palik W none".split())
_TRANSMISSIVE = {"dielectric", "roughdielectric", "thindielectric", "null", "mask"}


class BsdfHandlers:
    """The ``h_bsdf_*`` handlers of ``_Translator`` and their helpers."""

    def h_bsdf_default(self, p: _P) -> ET.Element:
        t = p.src_type
        if t in _ALLOWED["bsdf"]:
            return p.build()
        p.type = "diffuse"
        refl = _first(p.pop("reflectance"), p.pop("diffuseReflectance"))
        if refl is not None:
            p.put("reflectance", refl)
        p.warn(f"bsdf '{t}' has no Mitsuba 3 equivalent: 'diffuse' used"
               + (" with its reflectance" if refl is not None else " (grey 0.5)"))
        return p.build()

    def h_bsdf_diffuse(self, p: _P) -> ET.Element:
        if p.has("reflectance") and p.has("diffuseReflectance"):
            p.warn("diffuse: both reflectance and diffuseReflectance given; reflectance used",
                   p.line_of("diffuseReflectance"))
            p.pop("diffuseReflectance")
        return p.build()

    def h_bsdf_roughdiffuse(self, p: _P) -> ET.Element:
        p.type = "diffuse"
        alpha = p.find("alpha")
        shown = f" alpha {alpha[1].get('value')}" if alpha and alpha[1].get("value") else ""
        p.warn(f"bsdf 'roughdiffuse' -> 'diffuse': Oren-Nayar roughness{shown} dropped "
               "(Mitsuba 3 has no rough diffuse model)")
        p.pop("alpha")
        if p.has("useFastApprox"):
            p.warn("roughdiffuse: useFastApprox dropped with the roughness",
                   p.line_of("useFastApprox"))
            p.pop("useFastApprox")
        return self.h_bsdf_diffuse(p)

    def roughness(self, p: _P, rough_type: str) -> None:
        """Switch to the rough variant when a roughness is given; map the distribution."""
        present = [n for n in ("alpha", "alphaU", "alphaV", "distribution") if p.has(n)]
        if present and p.type != rough_type:
            p.warn(f"bsdf '{p.src_type}' with {', '.join(present)} -> '{rough_type}' (note: "
                   f"Mitsuba 0.6 ignored these on a smooth '{p.src_type}')")
            p.type = rough_type
        dist = p.find("distribution")
        if dist:
            v = dist[1].get("value", "").lower()
            if v not in ("beckmann", "ggx"):
                p.warn(f"{p.label()}: distribution '{v}' -> 'beckmann' (Mitsuba 3 has only "
                       "beckmann and ggx; alpha is kept as the Beckmann roughness)", dist[2])
                dist[1].set("value", "beckmann")
            else:
                dist[1].set("value", v)
        if p.type == "roughplastic" and (p.has("alphaU") or p.has("alphaV")):
            au, av = p.number("alphaU", 0.1), p.number("alphaV", 0.1)
            p.pop("alpha")
            a = math.sqrt((au or 0.1) * (av or 0.1))
            p.put("alpha", _el("float", value=_num(a)))
            p.warn(f"{p.label()}: anisotropic alphaU/alphaV -> isotropic alpha {_num(a)}")

    def h_bsdf_dielectric(self, p: _P) -> ET.Element:
        self.roughness(p, "roughdielectric")
        return p.build()

    h_bsdf_roughdielectric = h_bsdf_dielectric

    def h_bsdf_plastic(self, p: _P) -> ET.Element:
        self.roughness(p, "roughplastic")
        return p.build()

    h_bsdf_roughplastic = h_bsdf_plastic

    def h_bsdf_conductor(self, p: _P) -> ET.Element:
        self.roughness(p, "roughconductor")
        mat = p.find("material")
        has_nk = p.has("eta") or p.has("k")
        if mat:
            v = mat[1].get("value", "")
            if v not in _MATERIALS:
                near = v[:-6] if v.endswith("_palik") and v[:-6] in _MATERIALS else "Cu"
                p.warn(f"{p.label()}: material '{v}' unknown to Mitsuba 3: '{near}' used",
                       mat[2])
                mat[1].set("value", near)
        elif not has_nk:
            p.put("material", _el("string", value="Cu"))  # the 0.6 default (Mitsuba 3: none)
        ext = p.pop_item("extEta")
        if ext is not None:
            n = _ior(ext[1], 1.0)
            eta, k = p.find("eta"), p.find("k")
            if n is not None and abs(n - 1.0) < 1e-6:
                p.warn(f"{p.label()}: extEta = 1 dropped (Mitsuba 3 conductors have vacuum "
                       "outside; nothing changes)", ext[2])
            elif n is not None and not mat and all(
                    i is None or _const(i[1]) is not None for i in (eta, k)):
                for item in (eta, k):
                    if item is not None:
                        c = _const(item[1]) or (0.0, 0.0, 0.0)
                        item[1] = _rgb(None, [x / n for x in c])
                p.warn(f"{p.label()}: extEta {_num(n)} folded into eta and k (divided by it)",
                       ext[2])
            else:
                p.warn(f"{p.label()}: extEta dropped (cannot be folded into a named material or "
                       "textured eta/k); vacuum outside used", ext[2])
        return p.build()

    h_bsdf_roughconductor = h_bsdf_conductor

    def lobes(self, p: _P, kind: str, rd: ET.Element, rs: ET.Element, au: ET.Element,
              av: ET.Element | None, detail: str) -> ET.Element:
        """A diffuse + Beckmann specular sum (ward, phong) in Mitsuba 3 terms."""
        cd, cs = _const(rd), _const(rs)
        iso = av is None or (_const(au) is not None and _const(au) == _const(av))

        def alphas(into: ET.Element, allow_aniso: bool) -> None:
            if iso or not allow_aniso:
                a = au
                if not iso:
                    u, v = _const(au), _const(av)
                    a = _el("float", value=_num(math.sqrt(u[0] * v[0]))) if u and v else au
                into.append(_renamed(a, "alpha"))
            else:
                into.append(_renamed(au, "alpha_u"))
                into.append(_renamed(av, "alpha_v"))
            into.append(_el("string", "distribution", value="beckmann"))

        def specular(reflectance: ET.Element) -> ET.Element:
            s = ET.Element("bsdf", {"type": "roughconductor"})
            s.append(_el("string", "material", value="none"))
            s.append(_renamed(reflectance, "specular_reflectance"))
            alphas(s, True)
            return s

        if cd is not None and max(cd) <= 0.0:
            p.warn(f"bsdf '{kind}' ({detail}) -> 'roughconductor' (material none, tinted by "
                   "the specular reflectance, Beckmann): its diffuse reflectance is 0")
            out = specular(rs)
        elif cs is not None and max(cs) <= 0.0:
            p.warn(f"bsdf '{kind}' ({detail}) -> 'diffuse': its specular reflectance is 0")
            out = ET.Element("bsdf", {"type": "diffuse"})
            out.append(_renamed(rd, "reflectance"))
        elif cd is not None and cs is not None:
            md, ms = max(cd), max(cs)
            w = ms / (md + ms)
            out = ET.Element("bsdf", {"type": "blendbsdf"})
            out.append(_el("float", "weight", value=_num(w)))
            diffuse = ET.Element("bsdf", {"type": "diffuse"})
            diffuse.append(_rgb("reflectance", [x / (1 - w) for x in cd]))
            out.append(diffuse)
            out.append(specular(_rgb(None, [x / w for x in cs])))
            p.warn(f"bsdf '{kind}' ({detail}) -> 'blendbsdf' of 'diffuse' and 'roughconductor' "
                   f"(material none, Beckmann) with weight {_num(w)}: the two lobes' albedos "
                   "are kept, the specular lobe shape is approximated")
        else:
            out = ET.Element("bsdf", {"type": "roughplastic"})
            out.append(_renamed(rd, "diffuse_reflectance"))
            out.append(_renamed(rs, "specular_reflectance"))
            alphas(out, False)
            out.append(_el("boolean", "nonlinear", value="false"))
            p.warn(f"bsdf '{kind}' ({detail}) -> 'roughplastic' (Beckmann, nonlinear false): "
                   "textured reflectances; the specular lobe becomes Fresnel-weighted")
        for name, child, src in p.items:
            what = f"<{src.tag} name=\"{name}\">" if name is not None else \
                f"nested <{child.tag} type=\"{child.get('type')}\">"
            p.warn(f"bsdf '{kind}': {what} dropped: no Mitsuba 3 equivalent", src)
        return out

    def h_bsdf_ward(self, p: _P) -> ET.Element:
        variant = p.pop("variant")
        variant_name = variant.get("value", "balanced") if variant is not None else "balanced"
        alpha = p.pop("alpha")
        au = _first(p.pop("alphaU"), alpha, _el("float", value="0.1"))
        av = _first(p.pop("alphaV"), alpha, _el("float", value="0.1"))
        rd = _first(p.pop("diffuseReflectance"), _el("spectrum", value="0.5"))
        rs = _first(p.pop("specularReflectance"), _el("spectrum", value="0.2"))
        detail = f"variant {variant_name}"
        if (_const(au) == _const(av)) and _const(au) is not None:
            return self.lobes(p, "ward", rd, rs, au, None, f"{detail}, alpha {_num(_const(au)[0])}")
        return self.lobes(p, "ward", rd, rs, au, av, detail)

    def h_bsdf_phong(self, p: _P) -> ET.Element:
        n = p.number("exponent", 30.0)
        alpha = math.sqrt(2.0 / (max(n if n is not None else 30.0, 0.0) + 2.0))
        rd = _first(p.pop("diffuseReflectance"), _el("spectrum", value="0.5"))
        rs = _first(p.pop("specularReflectance"), _el("spectrum", value="0.2"))
        a = _el("float", value=_num(alpha))
        return self.lobes(p, "phong", rd, rs, a, None,
                          f"exponent {_num(n or 30.0)} -> alpha sqrt(2/(n+2)) = {_num(alpha)}")

    def h_bsdf_twosided(self, p: _P) -> ET.Element:
        nested = p.unnamed("bsdf")
        bad = [n for n in nested if self.transmissive(n)]
        if len(nested) == 1 and bad:
            p.warn(f"twosided around the transmissive bsdf '{self.type_of(bad[0])}' removed "
                   "(Mitsuba 3 forbids it); the nested bsdf is used as is")
            return self.unwrap(p, bad[0])
        return p.build()

    def type_of(self, e: ET.Element) -> str:
        if e.tag == "ref":
            target = self.defined.get(e.get("id", ""))
            return target.get("type", "?") if target is not None else "?"
        return e.get("type", "?")

    def transmissive(self, e: ET.Element) -> bool:
        if e.tag == "ref":
            target = self.defined.get(e.get("id", ""))
            return target is not None and self.transmissive(target)
        if e.get("type") in _TRANSMISSIVE:
            return True
        return e.get("type") in ("blendbsdf", "bumpmap", "normalmap") and any(
            self.transmissive(c) for c in e if self.kind(c) == "bsdf")

    def h_bsdf_coating(self, p: _P) -> ET.Element:
        nested = p.unnamed("bsdf")
        if not nested:
            p.warn(f"{p.src_type} without a nested bsdf: 'diffuse' used underneath")
            nested = [ET.Element("bsdf", {"type": "diffuse"})]
        base = nested[0]
        n_in = _ior(p.find("intIOR")[1] if p.has("intIOR") else None, _IOR["bk7"])
        n_out = _ior(p.find("extIOR")[1] if p.has("extIOR") else None, _IOR["air"])
        if n_in is None or n_out is None:
            p.warn(f"{p.src_type}: intIOR/extIOR not understood; 1.5 used")
            n_in, n_out = 1.5, 1.0
        for n in ("thickness", "sigmaA"):
            if p.has(n):
                p.warn(f"{p.src_type}: '{n}' dropped (Mitsuba 3 has no absorbing coating)",
                       p.line_of(n))
                p.pop(n)
        rough = p.src_type == "roughcoating" or p.has("alpha")
        alpha = p.pop("alpha") if rough else None
        dist = p.pop("distribution")
        spec = p.pop("specularReflectance")
        int_ior, ext_ior = p.pop("intIOR"), p.pop("extIOR")
        if base.tag != "ref" and base.get("type") == "diffuse":
            p.type = "roughplastic" if rough else "plastic"
            p.items = [i for i in p.items if i[1] is not base]
            refl = next((c for c in base if c.get("name") == "reflectance"), None)
            if refl is not None:
                p.put("diffuse_reflectance", refl)
            for name, e in (("int_ior", int_ior), ("ext_ior", ext_ior),
                            ("specular_reflectance", spec), ("alpha", alpha)):
                if e is not None:
                    p.put(name, e)
            if rough:
                p.put("distribution", _el("string", value=self.dist(p, dist)))
            p.warn(f"bsdf '{p.src_type}' over 'diffuse' -> '{p.type}' (nonlinear false): the "
                   "same layered model up to internal-reflection details")
            return p.build()
        f0 = ((n_in - n_out) / (n_in + n_out)) ** 2
        if f0 < 1e-5:
            p.warn(f"bsdf '{p.src_type}' with matching indices of refraction removed: the "
                   "nested bsdf is used as is")
            return self.unwrap(p, base)
        p.type = "blendbsdf"
        p.items = [i for i in p.items if i[1] is not base]
        p.put("weight", _el("float", value=_num(f0)))
        p.add(base)
        mirror = ET.Element("bsdf", {"type": "roughconductor" if rough else "conductor"})
        mirror.append(_el("string", "material", value="none"))
        if spec is not None:
            mirror.append(_renamed(spec, "specular_reflectance"))
        if rough:
            mirror.append(_renamed(_first(alpha, _el("float", value="0.1")), "alpha"))
            mirror.append(_el("string", "distribution", value=self.dist(p, dist)))
        p.add(mirror)
        p.warn(f"bsdf '{p.src_type}' -> 'blendbsdf' of the nested '{self.type_of(base)}' and a "
               f"{'rough ' if rough else ''}mirror with weight {_num(f0)} (Fresnel reflectance "
               "at normal incidence): refraction into the layer is not modelled")
        return p.build()

    h_bsdf_roughcoating = h_bsdf_coating

    def dist(self, p: _P, e: ET.Element | None) -> str:
        v = (e.get("value", "beckmann") if e is not None else "beckmann").lower()
        if v not in ("beckmann", "ggx"):
            p.warn(f"{p.label()}: distribution '{v}' -> 'beckmann'")
            return "beckmann"
        return v

    def h_bsdf_mixturebsdf(self, p: _P) -> ET.Element:
        nested = p.unnamed("bsdf")
        w = _floats(p.pop("weights").get("value", "") if p.has("weights") else "") or []
        p.pop("ensureEnergyConservation")
        if not nested:
            p.type = "diffuse"
            p.items = []
            p.warn("mixturebsdf without nested bsdfs: grey 'diffuse' used")
            return p.build()
        if len(w) != len(nested):
            p.warn("mixturebsdf: weights do not match the nested bsdfs; equal weights used")
            w = [1.0] * len(nested)
        total = sum(w)
        if abs(total - 1.0) > 1e-6:
            p.warn(f"mixturebsdf: weights sum to {_num(total)}; Mitsuba 3's blendbsdf mixes "
                   "normalised weights")
        acc, acc_w = nested[0], w[0]
        for b, wb in zip(nested[1:], w[1:], strict=True):
            blend = ET.Element("bsdf", {"type": "blendbsdf"})
            blend.append(_el("float", "weight", value=_num(wb / (acc_w + wb))))
            blend.append(acc)
            blend.append(b)
            acc, acc_w = blend, acc_w + wb
        for name, _child, src in p.items:
            if name is not None:
                p.warn(f"mixturebsdf: <{src.tag} name=\"{name}\"> dropped", src)
        p.warn("bsdf 'mixturebsdf' -> nested 'blendbsdf'")
        return self.unwrap(p, acc)

    def h_bsdf_difftrans(self, p: _P) -> ET.Element:
        p.type = "diffuse"
        t = p.pop("transmittance")
        p.items = []
        if t is not None:
            p.put("reflectance", t)
        p.warn("bsdf 'difftrans' -> 'diffuse' (Mitsuba 3 has no diffuse transmitter: the "
               "transmittance becomes a reflectance)")
        return p.build()

    def pre_bumpmap(self, el: ET.Element) -> float | None:
        """A 0.6 bump map's nested ``scale`` texture becomes Mitsuba 3's bumpmap ``scale``."""
        for child in el:
            if child.tag == "texture" and child.get("type") == "scale":
                s = next((c for c in child if c.get("name") == "scale"), None)
                inner = [c for c in child if c.tag == "texture"]
                v = _floats(s.get("value", "")) if s is not None else [1.0]
                if inner and v and len(v) == 1:
                    el.remove(child)
                    el.insert(0, inner[0])
                    return v[0]
        return None

    def h_bsdf_bumpmap(self, p: _P, scale: float | None = None) -> ET.Element:
        if scale is not None:
            p.put("scale", _el("float", value=_num(scale)))
        return p.build()
