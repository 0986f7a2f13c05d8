"""The Mitsuba 3 side of the translation: the plugins it emits and the parameters each takes.

``_ALLOWED[tag][type]`` is checked for every translated property, so a 0.6 parameter Mitsuba 3
does not know is dropped with a warning instead of failing the load. Also here: the 0.6 names
that are not a plain camelCase -> snake_case rename, and Mitsuba's named indices of refraction.
"""

from __future__ import annotations

# Mitsuba 3.9.1 parameters of the plugins the translator emits (checked with mitsuba.load_dict).
_SHAPE = "to_world flip_normals bsdf interior exterior emitter sensor"
_SENSOR = "to_world shutter_open shutter_close"
_CAMERA = f"{_SENSOR} near_clip far_clip"
_ROUGH = "distribution alpha alpha_u alpha_v sample_visible"
_DIEL = "int_ior ext_ior specular_reflectance specular_transmittance"
_M3: dict[str, dict[str, str]] = {
    "bsdf": {
        "diffuse": "reflectance", "dielectric": _DIEL, "thindielectric": _DIEL,
        "roughdielectric": f"{_DIEL} {_ROUGH}", "conductor": "material eta k specular_reflectance",
        "roughconductor": f"material eta k specular_reflectance {_ROUGH}",
        "plastic": "int_ior ext_ior diffuse_reflectance specular_reflectance nonlinear",
        "roughplastic": "int_ior ext_ior diffuse_reflectance specular_reflectance nonlinear "
                        "distribution alpha sample_visible",
        "twosided": "", "mask": "opacity", "bumpmap": "scale", "normalmap": "normalmap",
        "blendbsdf": "weight", "null": "", "measured": "filename",
    },
    "texture": {
        "bitmap": "filename filter_type wrap_mode raw to_uv format accel",
        "checkerboard": "color0 color1 to_uv", "mesh_attribute": "name scale",
        "uniform": "value", "srgb": "color",
    },
    "shape": {
        "obj": f"{_SHAPE} filename face_normals flip_tex_coords",
        "ply": f"{_SHAPE} filename face_normals flip_tex_coords",
        "serialized": f"{_SHAPE} filename shape_index face_normals",
        "sphere": f"{_SHAPE} center radius", "cylinder": f"{_SHAPE} p0 p1 radius",
        "rectangle": _SHAPE, "cube": _SHAPE, "disk": _SHAPE, "shapegroup": "",
        "instance": "to_world",
    },
    "emitter": {
        "area": "radiance", "point": "position intensity to_world",
        "spot": "intensity cutoff_angle beam_width texture to_world",
        "directional": "direction irradiance to_world", "constant": "radiance",
        "envmap": "filename scale to_world mis_compensation",
        "sunsky": "turbidity albedo latitude longitude timezone year month day hour minute "
                  "second sun_direction sun_scale sky_scale sun_aperture complex_sun to_world",
    },
    "sensor": {
        "perspective": f"{_CAMERA} fov fov_axis focal_length focus_distance "
                       "principal_point_offset_x principal_point_offset_y",
        "thinlens": f"{_CAMERA} fov fov_axis focal_length focus_distance aperture_radius",
        "orthographic": _CAMERA, "radiancemeter": f"{_SENSOR} origin direction",
        "irradiancemeter": "shutter_open shutter_close",
    },
    "film": {
        "hdrfilm": "width height file_format pixel_format component_format crop_offset_x "
                   "crop_offset_y crop_width crop_height sample_border",
    },
    "rfilter": {"box": "", "tent": "radius", "gaussian": "stddev", "mitchell": "B C",
                "catmullrom": "", "lanczos": "lobes"},
    "sampler": {"independent": "sample_count seed", "stratified": "sample_count seed jitter",
                "multijitter": "sample_count seed jitter", "ldsampler": "sample_count seed",
                "orthogonal": "sample_count seed strength jitter"},
    "integrator": {"path": "max_depth rr_depth hide_emitters",
                   "volpath": "max_depth rr_depth hide_emitters",
                   "direct": "emitter_samples bsdf_samples shading_samples hide_emitters",
                   "ptracer": "max_depth rr_depth hide_emitters samples_per_pass"},
    "medium": {"homogeneous": "albedo sigma_t scale sample_emitters",
               "heterogeneous": "albedo sigma_t scale sample_emitters"},
    "phase": {"isotropic": "", "hg": "g", "rayleigh": ""},
    "volume": {"gridvolume": "filename filter_type wrap_mode raw to_world",
               "constvolume": "value to_world"},
}
_ALLOWED = {tag: {t: frozenset(p.split()) for t, p in d.items()} for tag, d in _M3.items()}
_PLUGIN_TAGS = set(_M3) | {"subsurface", "camera", "luminaire"}
_ALIASES = {"camera": "sensor", "luminaire": "emitter"}
_PROPERTY_TAGS = {"integer", "float", "boolean", "string", "rgb", "srgb", "spectrum",
                  "blackbody", "point", "vector", "transform", "animation", "ref"}
# Per-plugin renames beyond camelCase -> snake_case (keyed by the Mitsuba 3 type).
_RENAME = {
    "diffuse": {"diffuseReflectance": "reflectance"},
    "hdrfilm": {"highQualityEdges": "sample_border"},
}
_SPECIAL_NAMES = {"intIOR": "int_ior", "extIOR": "ext_ior", "toUV": "to_uv"}
# Mitsuba's named indices of refraction (the same table in 0.6 and 3).
_IOR = {
    "vacuum": 1.0, "helium": 1.000036, "hydrogen": 1.000132, "air": 1.000277,
    "carbon dioxide": 1.00045, "water": 1.333, "acetone": 1.36, "ethanol": 1.361,
    "carbon tetrachloride": 1.461, "glycerol": 1.4729, "benzene": 1.501,
    "silicone oil": 1.52045, "bromine": 1.661, "water ice": 1.31, "fused quartz": 1.458,
    "pyrex": 1.47, "acrylic glass": 1.49, "polypropylene": 1.49, "bk7": 1.5046,
    "sodium chloride": 1.544, "amber": 1.55, "pet": 1.575, "diamond": 2.419,
}
