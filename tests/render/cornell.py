"""Cornell box variants the guided-rendering tests render: diffuse, glossy, textured, mirror/glass,
a big light, a polished floor."""

from __future__ import annotations


def cornell(mi, kind: str, res: int = 16):
    d = mi.cornell_box()
    d["sensor"]["film"].update({"width": res, "height": res, "rfilter": {"type": "box"}})
    if kind == "glossy":
        d["floor"]["bsdf"] = {"type": "roughconductor", "material": "Au", "alpha": 0.15}
        d["small-box"]["bsdf"] = {"type": "roughplastic", "alpha": 0.1}
    elif kind == "textured":
        d["floor"]["bsdf"] = {"type": "diffuse", "reflectance": {
            "type": "checkerboard", "color0": 0.05, "color1": 0.9,
            "to_uv": mi.ScalarTransform4f().scale([8, 8, 1])}}
        d["back"]["bsdf"] = {"type": "diffuse", "reflectance": {
            "type": "checkerboard", "color0": {"type": "rgb", "value": [0.8, 0.1, 0.1]},
            "color1": {"type": "rgb", "value": [0.1, 0.1, 0.8]},
            "to_uv": mi.ScalarTransform4f().scale([5, 5, 1])}}
    elif kind == "mirror":
        d["back"]["bsdf"] = {"type": "conductor"}
        d["small-box"]["bsdf"] = {"type": "plastic"}
        d["large-box"]["bsdf"] = {"type": "dielectric"}
    elif kind == "biglight":  # guide and NEE compete for the light: MIS errors show most
        t = mi.ScalarTransform4f()
        d["light"]["to_world"] = (t.translate([0, 0.99, 0]) @ t.rotate([1, 0, 0], 90)
                                  @ t.scale([0.8, 0.8, 1]))
        d["light"]["emitter"]["radiance"]["value"] = [2.0, 1.5, 1.0]
    elif kind == "polished":  # a near-specular floor: guiding it cannot beat its BSDF
        d["floor"]["bsdf"] = {"type": "roughconductor", "material": "Al", "alpha": 0.02}
    return mi.load_dict(d)
