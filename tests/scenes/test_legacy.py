"""Legacy Mitsuba 0.6 XML -> Mitsuba 3 XML (pipeline.scenes.legacy)."""

from __future__ import annotations

import math
import os
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from pipeline.errors import InputError
from pipeline.scenes.legacy import LegacyTranslation, is_legacy_xml, translate_legacy


def legacy(tmp_path: Path, body: str, name: str = "scene.xml",
           version: str = "0.6.0") -> Path:
    path = tmp_path / name
    body = body.lstrip("\n")  # the body's first line is line 3 of the file
    path.write_text(f'<?xml version="1.0"?>\n<scene version="{version}">\n{body}\n</scene>\n')
    return path


def translate(tmp_path: Path, body: str,
              missing_textures: str = "grey") -> tuple[ET.Element, LegacyTranslation]:
    tr = translate_legacy(legacy(tmp_path, body), missing_textures=missing_textures)
    return ET.fromstring(tr.xml), tr


def prop(el: ET.Element, name: str) -> ET.Element:
    found = [c for c in el if c.get("name") == name]
    assert len(found) == 1, (name, ET.tostring(el, encoding="unicode"))
    return found[0]


def value(el: ET.Element, name: str) -> str:
    return prop(el, name).get("value", "")


def floats(text: str) -> list[float]:
    return [float(x) for x in text.replace(",", " ").split()]


def names(el: ET.Element) -> set[str]:
    return {c.get("name", "") for c in el if c.get("name")}


def warned(tr: LegacyTranslation, *words: str) -> list[str]:
    hits = [w for w in tr.warnings if all(x in w for x in words)]
    assert hits, (words, tr.warnings)
    return hits


# detection and errors -----------------------------------------------------------------------

def test_is_legacy_xml(tmp_path):
    assert is_legacy_xml(legacy(tmp_path, "", "a.xml"))
    assert is_legacy_xml(legacy(tmp_path, "", "b.xml", version="0.5.0"))
    assert not is_legacy_xml(legacy(tmp_path, "", "c.xml", version="3.0.0"))
    (tmp_path / "d.xml").write_text("not xml at all <")
    assert not is_legacy_xml(tmp_path / "d.xml")
    assert not is_legacy_xml(tmp_path / "missing.xml")


def test_not_xml_is_an_input_error_with_file_and_line(tmp_path):
    bad = tmp_path / "broken.xml"
    bad.write_text('<scene version="0.6.0">\n  <bsdf type="diffuse">\n</scene>\n')
    with pytest.raises(InputError, match=r"broken\.xml:3: XML syntax error"):
        translate_legacy(bad)


def test_mitsuba3_file_is_not_legacy(tmp_path):
    with pytest.raises(InputError, match=r"m3\.xml:2: .*'3\.0\.0' is not a legacy"):
        translate_legacy(legacy(tmp_path, "", "m3.xml", version="3.0.0"))


def test_missing_version_and_missing_file(tmp_path):
    path = tmp_path / "nover.xml"
    path.write_text("<scene>\n</scene>\n")
    with pytest.raises(InputError, match=r"nover\.xml:1: <scene> has no version"):
        translate_legacy(path)
    with pytest.raises(InputError, match=r"absent\.xml: cannot read"):
        translate_legacy(tmp_path / "absent.xml")
    other = tmp_path / "other.xml"
    other.write_text('<foo version="0.6.0"/>')
    with pytest.raises(InputError, match=r"other\.xml:1: the root element is <foo>"):
        translate_legacy(other)


# parameters, names, values ------------------------------------------------------------------

def test_defaults_substituted_and_version_bumped(tmp_path):
    root, tr = translate(tmp_path, """
        <default name="method" value="path"/>
        <default name="depth" value="7"/>
        <integrator type="$method"><integer name="maxDepth" value="$depth"/></integrator>
        <sensor type="perspective"><float name="fov" value="$fovv"/></sensor>""")
    assert root.get("version") == "3.0.0"
    assert root.find("default") is None
    integ = root.find("integrator")
    assert integ.get("type") == "path" and value(integ, "max_depth") == "7"
    assert value(root.find("sensor"), "fov") == "$fovv"
    warned(tr, "scene.xml:6:", "$fovv has no <default>")


def test_camel_case_names_become_snake_case(tmp_path):
    root, tr = translate(tmp_path, """
        <sensor type="perspective">
            <float name="fov" value="40"/><string name="fovAxis" value="y"/>
            <float name="nearClip" value="0.1"/><float name="farClip" value="100"/>
            <float name="focusDistance" value="3"/>
            <transform name="toWorld"><lookat origin="0,0,5" target="0,0,0" up="0,1,0"/></transform>
            <sampler type="independent"><integer name="sampleCount" value="8"/></sampler>
            <film type="hdrfilm"><integer name="width" value="8"/><integer name="height" value="6"/>
              <boolean name="banner" value="false"/><boolean name="highQualityEdges" value="true"/>
                <rfilter type="gaussian"><float name="stddev" value="0.4"/></rfilter></film>
        </sensor>
        <shape type="obj"><string name="filename" value="m.obj"/>
            <boolean name="faceNormals" value="true"/><boolean name="flipNormals" value="true"/>
        </shape>
        <shape type="sphere"><emitter type="spot"><float name="cutoffAngle" value="30"/>
            <float name="beamWidth" value="20"/></emitter></shape>
        <bsdf type="dielectric" id="g"><string name="intIOR" value="bk7"/>
            <float name="extIOR" value="1"/></bsdf>""")
    sensor = root.find("sensor")
    assert names(sensor) == {"fov", "fov_axis", "near_clip", "far_clip", "focus_distance",
                             "to_world"}
    assert value(sensor.find("sampler"), "sample_count") == "8"
    film = sensor.find("film")
    assert names(film) == {"width", "height", "sample_border"}
    warned(tr, "scene.xml:10:", "banner", "dropped")
    assert names(root.find("shape")) == {"filename", "face_normals", "flip_normals"}
    spot = root.find("shape/emitter")
    assert names(spot) == {"cutoff_angle", "beam_width"}
    assert names(root.find("bsdf")) == {"int_ior", "ext_ior"}
    warned(tr, "m.obj", "not found")


def test_colours(tmp_path):
    root, tr = translate(tmp_path, """
        <bsdf type="diffuse" id="a"><srgb name="reflectance" value="0.5"/></bsdf>
        <bsdf type="diffuse" id="b"><srgb name="reflectance" value="#ff8000"/></bsdf>
        <bsdf type="diffuse" id="c"><rgb name="reflectance" value=".8,.8,.4"/></bsdf>
        <bsdf type="diffuse" id="d"><spectrum name="reflectance" value="0.25"/></bsdf>
        <bsdf type="diffuse" id="e"><spectrum name="reflectance" value=".6,.8,.1"/></bsdf>
        <bsdf type="diffuse" id="f"><spectrum name="reflectance" value="400:0.1, 700:0.5"/></bsdf>
        <bsdf type="diffuse" id="g"><rgb name="reflectance" value="0.2" intent="reflectance"/>
            </bsdf>
        <shape type="sphere"><emitter type="area">
            <blackbody name="radiance" temperature="3000K" scale="2"/></emitter></shape>""")
    b = {e.get("id"): prop(e, "reflectance") for e in root.findall("bsdf")}
    assert b["a"].tag == "rgb" and floats(b["a"].get("value")) == pytest.approx([0.214041] * 3,
                                                                             abs=1e-5)
    assert floats(b["b"].get("value")) == pytest.approx([1.0, 0.2158605, 0.0], abs=1e-5)
    assert floats(b["c"].get("value")) == pytest.approx([0.8, 0.8, 0.4])
    assert b["d"].tag == "spectrum" and b["d"].get("value") == "0.25"
    assert b["e"].tag == "rgb" and floats(b["e"].get("value")) == pytest.approx([0.6, 0.8, 0.1])
    warned(tr, "scene.xml:7:", "3 values read as linear rgb")
    assert b["f"].tag == "spectrum" and b["f"].get("value") == "400:0.1, 700:0.5"
    assert floats(b["g"].get("value")) == pytest.approx([0.2] * 3)
    warned(tr, "scene.xml:9:", "intent")
    rad = root.find("shape/emitter/rgb")
    r, g, bl = floats(rad.get("value"))
    assert r > g > bl > 0 and r > 100  # a 3000 K blackbody in W/(m^2 sr nm), scaled by 2
    warned(tr, "scene.xml:12:", "blackbody", "rgb")


def test_transforms(mi, tmp_path):
    root, tr = translate(tmp_path, """
        <shape type="rectangle" id="r"><transform name="toWorld">
            <scale x=".5" y=".5"/><translate y="20"/><rotate z="1" angle="90"/>
            <shear value="1"/></transform></shape>""")
    ops = [op.tag for op in root.find("shape/transform")]
    assert ops == ["scale", "translate", "rotate"]
    warned(tr, "scene.xml:5:", "<shear> dropped")
    path = tmp_path / "m3.xml"
    path.write_text(tr.xml)
    bbox = mi.load_file(str(path)).shapes()[0].bbox()
    assert list(bbox.min) == pytest.approx([-20.5, -0.5, 0.0], abs=1e-5)
    assert list(bbox.max) == pytest.approx([-19.5, 0.5, 0.0], abs=1e-5)


def test_include_is_inlined(tmp_path):
    (tmp_path / "mats.xml").write_text(
        '<scene version="0.6.0">\n<bsdf type="roughdiffuse" id="m"/>\n</scene>')
    root, tr = translate(tmp_path, '<include filename="mats.xml"/>'
                                   '<shape type="sphere"><ref id="m"/></shape>')
    assert root.find("bsdf").get("type") == "diffuse"
    warned(tr, "mats.xml:2:", "roughdiffuse")


# integrators --------------------------------------------------------------------------------

def test_sppm_becomes_path_with_its_depth(tmp_path):
    root, tr = translate(tmp_path, """
        <default name="method" value="sppm"/>
        <integrator type="$method">
            <integer name="maxDepth" value="6"/>
            <integer name="photonCount" value="100000"/>
            <boolean name="dualBuffer" value="false"/>
        </integrator>""")
    integ = root.find("integrator")
    assert integ.get("type") == "path" and names(integ) == {"max_depth"}
    assert value(integ, "max_depth") == "6"
    warned(tr, "scene.xml:4:", "sppm", "'path'")
    warned(tr, "scene.xml:6:", "photonCount", "dropped")
    warned(tr, "scene.xml:7:", "dualBuffer", "dropped")


def test_volumetric_integrator_with_media_becomes_volpath(tmp_path):
    root, _ = translate(tmp_path, """
        <integrator type="bdpt"><integer name="maxDepth" value="9"/></integrator>
        <medium type="homogeneous" id="fog"><rgb name="sigmaA" value="0.1"/>
            <rgb name="sigmaS" value="0.3"/></medium>""")
    assert root.find("integrator").get("type") == "volpath"
    fog = root.find("medium")
    assert floats(value(fog, "sigma_t")) == pytest.approx([0.4] * 3)
    assert floats(value(fog, "albedo")) == pytest.approx([0.75] * 3)


# BSDFs --------------------------------------------------------------------------------------

def test_ward_without_diffuse_becomes_a_tinted_rough_mirror(tmp_path):
    root, tr = translate(tmp_path, """
        <bsdf type="ward" id="lamp">
            <spectrum name="diffuseReflectance" value="0"/>
            <rgb name="specularReflectance" value="0.616 0.4752 0.352"/>
            <float name="alpha" value="0.4"/>
        </bsdf>
        <bsdf type="ward" id="aniso"><spectrum name="diffuseReflectance" value="0"/>
            <float name="alphaU" value="0.1"/><float name="alphaV" value="0.3"/></bsdf>""")
    lamp, aniso = root.findall("bsdf")
    assert lamp.get("type") == "roughconductor" and lamp.get("id") == "lamp"
    assert value(lamp, "material") == "none" and value(lamp, "distribution") == "beckmann"
    assert floats(value(lamp, "specular_reflectance")) == pytest.approx([0.616, 0.4752, 0.352])
    assert value(lamp, "alpha") == "0.4"
    warned(tr, "scene.xml:3:", "ward", "roughconductor")
    assert value(aniso, "alpha_u") == "0.1" and value(aniso, "alpha_v") == "0.3"


def test_phong_keeps_both_lobes_and_maps_the_exponent(tmp_path):
    root, tr = translate(tmp_path, """
        <bsdf type="phong" id="p">
            <rgb name="diffuseReflectance" value="0.6 0.5 0.4"/>
            <rgb name="specularReflectance" value="0.2 0.2 0.2"/>
            <float name="exponent" value="30"/>
        </bsdf>
        <texture type="bitmap" id="t"><string name="filename" value="t.png"/></texture>
        <bsdf type="phong" id="q"><ref name="diffuseReflectance" id="t"/></bsdf>""")
    p, q = root.findall("bsdf")
    alpha = math.sqrt(2 / 32)
    assert p.get("type") == "blendbsdf"
    w = float(value(p, "weight"))
    diffuse, spec = p.findall("bsdf")
    assert diffuse.get("type") == "diffuse" and spec.get("type") == "roughconductor"
    # (1 - w) * diffuse + w * specular reproduces the 0.6 lobe albedos
    assert [(1 - w) * x for x in floats(value(diffuse, "reflectance"))] == pytest.approx(
        [0.6, 0.5, 0.4], abs=1e-5)
    assert [w * x for x in floats(value(spec, "specular_reflectance"))] == pytest.approx(
        [0.2] * 3, abs=1e-5)
    assert float(value(spec, "alpha")) == pytest.approx(alpha, rel=1e-5)
    warned(tr, "scene.xml:3:", "phong", "blendbsdf")
    # a textured phong becomes roughplastic with the same alpha
    assert q.get("type") == "roughplastic" and value(q, "nonlinear") == "false"
    assert float(value(q, "alpha")) == pytest.approx(alpha, rel=1e-5)
    assert prop(q, "diffuse_reflectance").tag == "ref"
    assert value(q, "distribution") == "beckmann"
    warned(tr, "scene.xml:9:", "phong", "roughplastic")


def test_rough_variants_and_roughdiffuse(tmp_path):
    root, tr = translate(tmp_path, """
        <bsdf type="dielectric" id="g"><float name="intIOR" value="1.5"/>
            <float name="alpha" value="0.05"/></bsdf>
        <bsdf type="conductor" id="m"><string name="material" value="Al"/>
            <float name="alpha" value="0.1"/></bsdf>
        <bsdf type="plastic" id="p"><string name="distribution" value="phong"/></bsdf>
        <bsdf type="roughdiffuse" id="r"><rgb name="reflectance" value="0.1"/>
            <float name="alpha" value="1"/></bsdf>""")
    b = {e.get("id"): e for e in root.findall("bsdf")}
    assert b["g"].get("type") == "roughdielectric" and value(b["g"], "alpha") == "0.05"
    assert b["m"].get("type") == "roughconductor" and value(b["m"], "material") == "Al"
    assert b["p"].get("type") == "roughplastic" and value(b["p"], "distribution") == "beckmann"
    assert b["r"].get("type") == "diffuse" and names(b["r"]) == {"reflectance"}
    warned(tr, "scene.xml:3:", "roughdielectric")
    warned(tr, "scene.xml:5:", "roughconductor")
    warned(tr, "scene.xml:7:", "distribution 'phong' -> 'beckmann'")
    warned(tr, "scene.xml:8:", "roughdiffuse", "Oren-Nayar")


def test_conductor_details(tmp_path):
    root, tr = translate(tmp_path, """
        <bsdf type="conductor" id="default"/>
        <bsdf type="roughconductor" id="nk"><rgb name="eta" value="2, 1, 0.5"/>
            <rgb name="k" value="8, 6, 4"/><float name="extEta" value="2"/>
            <rgb name="specularReflectance" value="0.5"/></bsdf>
        <bsdf type="conductor" id="w"><string name="material" value="W_palik"/></bsdf>""")
    b = {e.get("id"): e for e in root.findall("bsdf")}
    assert value(b["default"], "material") == "Cu"  # the 0.6 default, explicit
    assert floats(value(b["nk"], "eta")) == pytest.approx([1.0, 0.5, 0.25])
    assert floats(value(b["nk"], "k")) == pytest.approx([4.0, 3.0, 2.0])
    assert "ext_eta" not in names(b["nk"]) and "specular_reflectance" in names(b["nk"])
    warned(tr, "scene.xml:5:", "extEta 2 folded")
    assert value(b["w"], "material") == "W"
    warned(tr, "scene.xml:7:", "W_palik")


def test_coating(tmp_path):
    root, tr = translate(tmp_path, """
        <bsdf type="coating" id="a"><bsdf type="diffuse"><rgb name="reflectance" value="0.3"/>
            </bsdf><string name="intIOR" value="water"/></bsdf>
        <bsdf type="coating" id="b"><bsdf type="conductor"><string name="material" value="Cu"/>
            </bsdf><float name="intIOR" value="1.5"/></bsdf>""")
    a, b = root.findall("bsdf")
    assert a.get("type") == "plastic" and value(a, "int_ior") == "water"
    assert floats(value(a, "diffuse_reflectance")) == pytest.approx([0.3] * 3)
    assert b.get("type") == "blendbsdf"
    assert float(value(b, "weight")) == pytest.approx(((1.5 - 1.000277) / 2.500277) ** 2,
                                                      rel=1e-4)
    assert [c.get("type") for c in b.findall("bsdf")] == ["conductor", "conductor"]
    warned(tr, "scene.xml:5:", "coating", "blendbsdf")


def test_twosided_mask_and_transmissive(tmp_path):
    root, tr = translate(tmp_path, """
        <bsdf type="dielectric" id="glass"/>
        <bsdf type="twosided" id="ts"><ref id="glass"/></bsdf>
        <bsdf type="mask" id="leaf"><spectrum name="opacity" value="0.5"/>
            <bsdf type="twosided"><bsdf type="diffuse"/></bsdf></bsdf>""")
    b = {e.get("id"): e for e in root.findall("bsdf")}
    assert b["ts"].get("type") == "dielectric"
    warned(tr, "scene.xml:4:", "twosided", "transmissive")
    assert b["leaf"].get("type") == "mask" and b["leaf"].find("bsdf").get("type") == "twosided"


def test_unknown_things_are_dropped_or_replaced(tmp_path):
    root, tr = translate(tmp_path, """
        <bsdf type="irawan" id="cloth"><rgb name="kd" value="0.3"/></bsdf>
        <shape type="hair" id="h"><string name="filename" value="x.hair"/></shape>
        <shape type="instance"><ref id="h"/></shape>
        <emitter type="collimated"/>
        <shape type="sphere"><ref id="cloth"/><float name="bogusThing" value="1"/></shape>
        <frobnicate/>""")
    assert root.find("bsdf").get("type") == "diffuse"
    warned(tr, "scene.xml:3:", "irawan")
    warned(tr, "scene.xml:3:", "kd", "dropped")
    warned(tr, "scene.xml:4:", "hair", "dropped")
    warned(tr, "scene.xml:5:", "<ref id=\"h\"> dropped")
    warned(tr, "scene.xml:6:", "collimated", "dropped")
    warned(tr, "scene.xml:7:", "bogusThing", "dropped")
    warned(tr, "scene.xml:8:", "<frobnicate>")
    assert [s.get("type") for s in root.findall("shape")] == ["instance", "sphere"]


# textures and shapes ------------------------------------------------------------------------

def test_bitmap_textures(tmp_path):
    (tmp_path / "tex").mkdir()
    for n in ("a.png", "b.jpg", "c.png"):
        (tmp_path / "tex" / n).write_bytes(b"")
    root, tr = translate(tmp_path, """
        <texture type="bitmap" id="a"><string name="filename" value="tex/a.png"/>
            <float name="gamma" value="1"/><string name="filterType" value="trilinear"/>
            <string name="wrapMode" value="zero"/><float name="uscale" value="2"/></texture>
        <texture type="bitmap" id="b"><string name="filename" value="tex/b.jpg"/>
            <float name="gamma" value="2.2"/><string name="filterType" value="nearest"/>
            <integer name="maxAnisotropy" value="8"/></texture>
        <texture type="bitmap" id="c"><string name="filename" value="./tex/c.png"/>
            <float name="gamma" value="-1"/></texture>
        <texture type="bitmap" id="gone"><string name="filename" value="tex/none.png"/></texture>
        <bsdf type="diffuse"><texture name="diffuseReflectance" type="bitmap">
            <string name="filename" value="tex/a.png"/></texture></bsdf>""")
    t = {e.get("id"): e for e in root.findall("texture")}
    assert value(t["a"], "raw") == "true" and value(t["a"], "filter_type") == "bilinear"
    assert value(t["a"], "wrap_mode") == "clamp"
    assert [op.tag for op in prop(t["a"], "to_uv")] == ["scale", "translate"]
    warned(tr, "scene.xml:4:", "trilinear", "bilinear")
    warned(tr, "scene.xml:5:", "zero", "clamp")
    assert "raw" not in names(t["b"]) and value(t["b"], "filter_type") == "nearest"
    warned(tr, "scene.xml:7:", "gamma 2.2", "sRGB")
    warned(tr, "scene.xml:8:", "maxAnisotropy", "dropped")
    assert names(t["c"]) == {"filename"} and value(t["c"], "filename") == "./tex/c.png"
    assert t["gone"].get("type") == "srgb"
    warned(tr, "scene.xml:11:", "none.png", "not found")
    nested = root.find("bsdf/texture")
    assert nested.get("name") == "reflectance"
    # By default a missing texture is bad input, named with its file and line.
    with pytest.raises(InputError, match=r"scene.xml:3: texture 'bitmap': file 'tex/none.png' "
                                         "not found"):
        translate(tmp_path, """
        <texture type="bitmap" id="gone"><string name="filename" value="tex/none.png"/></texture>
        """, missing_textures="error")
    assert tr.assets == sorted((tmp_path / "tex" / n).resolve() for n in ("a.png", "b.jpg",
                                                                          "c.png"))


def test_max_smooth_angle(tmp_path):
    flat = "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n"
    (tmp_path / "plain.obj").write_text(flat)
    (tmp_path / "normals.obj").write_text(flat + "vn 0 0 1\n")
    root, tr = translate(tmp_path, """
        <shape type="obj"><string name="filename" value="plain.obj"/>
            <float name="maxSmoothAngle" value="30"/></shape>
        <shape type="obj"><string name="filename" value="normals.obj"/>
            <float name="maxSmoothAngle" value="30"/></shape>""")
    plain, normals = root.findall("shape")
    assert value(plain, "face_normals") == "true"
    assert names(normals) == {"filename"}
    warned(tr, "scene.xml:4:", "maxSmoothAngle 30 -> face_normals")
    warned(tr, "scene.xml:6:", "maxSmoothAngle", "file's own vertex normals")


# sun and sky --------------------------------------------------------------------------------

def sun_position_06(hour: float) -> np.ndarray:
    """The sun direction Mitsuba 0.6 computed (sun.h, defaults: Tokyo, 2010-07-10), y-up."""
    lat, lon, tz, year, month, day = 35.6894, 139.6917, 9.0, 2010, 7, 10
    dec_hours = hour - tz
    a1 = int((month - 14) / 12)
    jdn = (int(1461 * (year + 4800 + a1) / 4) + int(367 * (month - 2 - 12 * a1) / 12)
           - int(3 * int((year + 4900 + a1) / 100) / 4) + day - 32075)
    n = jdn - 0.5 + dec_hours / 24.0 - 2451545.0
    omega = 2.1429 - 0.0010394594 * n
    mean_lon = 4.8950630 + 0.017202791698 * n
    anomaly = 6.2400600 + 0.0172019699 * n
    ecl = (mean_lon + 0.03341607 * math.sin(anomaly) + 0.00034894 * math.sin(2 * anomaly)
           - 0.0001134 - 0.0000203 * math.sin(omega))
    obl = 0.4090928 - 6.2140e-9 * n + 0.0000396 * math.cos(omega)
    ra = math.atan2(math.cos(obl) * math.sin(ecl), math.cos(ecl)) % (2 * math.pi)
    dec = math.asin(math.sin(obl) * math.sin(ecl))
    ha = math.radians((6.6974243242 + 0.0657098283 * n + dec_hours) * 15 + lon) - ra
    la = math.radians(lat)
    zen = math.acos(math.cos(la) * math.cos(ha) * math.cos(dec) + math.sin(dec) * math.sin(la))
    az = math.atan2(-math.sin(ha), math.tan(dec) * math.cos(la) - math.sin(la) * math.cos(ha))
    return np.array([math.sin(az) * math.sin(zen), math.cos(zen), -math.cos(az) * math.sin(zen)])


def brightest_direction(mi, emitter) -> np.ndarray:
    import drjit as dr

    theta, phi = np.meshgrid(np.linspace(0, math.pi, 360), np.linspace(-math.pi, math.pi, 720),
                             indexing="ij")
    d = np.stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)],
                 -1).reshape(-1, 3)
    si = dr.zeros(mi.SurfaceInteraction3f, len(d))
    si.wi = mi.Vector3f(*(-d.T))
    v = emitter.eval(si)
    return d[int(np.argmax(np.array(v[0]) + np.array(v[1]) + np.array(v[2])))]


def test_sunsky_parameters_and_sun_position(mi, tmp_path):
    root, tr = translate(tmp_path, """
        <emitter type="sunsky">
            <transform name="toWorld"><rotate y="1" angle="-30"/><rotate x="1" angle="90"/>
            </transform>
            <float name="hour" value="9"/><float name="turbidity" value="5"/>
            <float name="sunRadiusScale" value="4"/><float name="stretch" value="1.2"/>
            <float name="samplingWeight" value="1"/>
        </emitter>""")
    sky = root.find("emitter")
    assert sky.get("type") == "sunsky"
    assert value(sky, "hour") == "9" and value(sky, "turbidity") == "5"
    assert float(value(sky, "sun_aperture")) == pytest.approx(4 * 0.5358)
    assert value(sky, "albedo") == "0.15"
    assert [op.tag for op in prop(sky, "to_world")] == ["matrix", "rotate", "rotate"]
    warned(tr, "scene.xml:3:", "sunsky", "sun_aperture")
    warned(tr, "scene.xml:7:", "stretch", "dropped")
    warned(tr, "scene.xml:8:", "samplingWeight", "dropped")
    # the sun is where 0.6 put it: toWorld applied to 0.6's y-up local direction
    path = tmp_path / "m3.xml"
    path.write_text(tr.xml)
    emitter = mi.load_file(str(path)).emitters()[0]
    rx = np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]], dtype=float)  # rotate x 90
    c, s = math.cos(math.radians(-30)), math.sin(math.radians(-30))
    ry = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    expected = rx @ ry @ sun_position_06(9.0)
    got = brightest_direction(mi, emitter)
    assert math.degrees(math.acos(np.clip(got @ expected, -1, 1))) < 1.5


def test_sun_and_sky_alone(tmp_path):
    root, tr = translate(tmp_path, """
        <emitter type="sun"><float name="scale" value="2"/></emitter>
        <emitter type="sky"><float name="scale" value="3"/>
            <float name="turbidity" value="12"/></emitter>""")
    sun, sky = root.findall("emitter")
    assert value(sun, "sun_scale") == "2" and value(sun, "sky_scale") == "0"
    assert value(sky, "sun_scale") == "0" and value(sky, "sky_scale") == "3"
    assert value(sky, "turbidity") == "10"
    warned(tr, "scene.xml:5:", "turbidity 12 clamped")


# a complete scene ---------------------------------------------------------------------------

TINY = """
    <default name="spp" value="4"/>
    <integrator type="bdpt"><integer name="maxDepth" value="4"/></integrator>
    <sensor type="perspective">
        <float name="fov" value="45"/><float name="focusDistance" value="4"/>
        <transform name="toWorld"><lookat origin="0, -4, 1" target="0, 0, 0.5" up="0, 0, 1"/>
        </transform>
        <sampler type="independent"><integer name="sampleCount" value="$spp"/></sampler>
        <film type="hdrfilm"><integer name="width" value="32"/><integer name="height" value="24"/>
            <boolean name="banner" value="false"/><rfilter type="box"/></film>
    </sensor>
    <bsdf type="phong" id="shiny"><srgb name="diffuseReflectance" value="0.7, 0.3, 0.2"/>
        <float name="exponent" value="50"/></bsdf>
    <shape type="sphere"><point name="center" x="0" y="0" z="0.5"/>
        <float name="radius" value="0.5"/>
        <ref id="shiny"/></shape>
    <shape type="rectangle"><transform name="toWorld"><scale value="3"/></transform>
        <bsdf type="roughdiffuse"/></shape>
    <shape type="rectangle"><transform name="toWorld"><rotate x="1" angle="180"/>
        <translate z="3"/></transform>
        <emitter type="area"><spectrum name="radiance" value="5"/>
            <float name="samplingWeight" value="1"/></emitter></shape>
"""


def test_tiny_scene_loads_and_renders(mi, tmp_path):
    tr = translate_legacy(legacy(tmp_path, TINY, "tiny.xml"))
    out = tmp_path / "tiny3.xml"
    out.write_text(tr.xml)
    scene = mi.load_file(str(out))
    img = np.array(mi.render(scene, spp=4))
    assert img.shape == (24, 32, 3)
    assert np.isfinite(img).all() and img.min() >= 0 and img.mean() > 0.01
    assert all(w.startswith("tiny.xml:") for w in tr.warnings)


EXOTIC = """
    <integrator type="irrcache"><integer name="resolution" value="14"/>
        <integrator type="volpath_simple"><integer name="maxDepth" value="5"/></integrator>
    </integrator>
    <sensor type="thinlens">
        <float name="focusDistance" value="4"/><float name="apertureRadius" value="0.01"/>
        <transform name="toWorld"><lookat origin="0,-5,1" target="0,0,0"/></transform>
        <sampler type="halton"><integer name="sampleCount" value="4"/></sampler>
        <film type="ldrfilm"><integer name="width" value="16"/><integer name="height" value="12"/>
            <string name="fileFormat" value="png"/><float name="exposure" value="1"/>
            <rfilter type="mitchell"><float name="B" value="0.3"/></rfilter></film>
    </sensor>
    <medium type="homogeneous" id="fog"><string name="material" value="Ketchup"/>
        <phase type="hg"><float name="g" value="0.3"/></phase></medium>
    <texture type="checkerboard" id="checks"><srgb name="color0" value="#202020"/>
        <float name="uscale" value="8"/></texture>
    <bsdf type="mixturebsdf" id="mix"><string name="weights" value="0.3, 0.7"/>
        <bsdf type="diffuse"><ref name="reflectance" id="checks"/></bsdf>
        <bsdf type="roughconductor"><string name="distribution" value="as"/>
            <float name="alphaU" value="0.1"/><float name="alphaV" value="0.3"/></bsdf>
    </bsdf>
    <bsdf type="bumpmap" id="bumpy">
        <texture type="scale"><float name="scale" value="5"/>
            <texture type="bitmap"><string name="filename" value="tex.png"/></texture></texture>
        <bsdf type="plastic"><srgb name="diffuseReflectance" value="0.2, 0.4, 0.8"/></bsdf>
    </bsdf>
    <bsdf type="difftrans" id="paper"><spectrum name="transmittance" value="0.5"/></bsdf>
    <bsdf type="diffuse" id="vc"><texture name="reflectance" type="vertexcolors"/></bsdf>
    <bsdf type="twosided" id="two"><bsdf type="hk"/></bsdf>
    <shape type="shapegroup" id="grp"><shape type="obj"><string name="filename" value="tri.obj"/>
        <ref id="paper"/></shape></shape>
    <shape type="instance"><ref id="grp"/>
        <transform name="toWorld"><translate x="2"/></transform></shape>
    <shape type="cube"><transform name="toWorld"><scale value="0.3"/></transform>
        <ref id="mix"/></shape>
    <shape type="disk"><ref id="bumpy"/></shape>
    <shape type="cylinder"><point name="p0" x="1"/><point name="p1" x="1" z="1"/>
        <ref id="two"/></shape>
    <shape type="sphere"><point name="center" value="-1, 0, 0.5"/><float name="radius" value="0.3"/>
        <ref id="vc"/><ref name="interior" id="fog"/></shape>
    <shape type="rectangle"><animation name="toWorld">
        <transform time="0"><translate z="3"/></transform>
        <transform time="1"><translate z="4"/></transform></animation></shape>
    <emitter type="point"><point name="position" x="0" y="0" z="3"/>
        <spectrum name="intensity" value="10"/></emitter>
    <emitter type="spot"><transform name="toWorld"><lookat origin="0,0,4" target="0,0,0"/>
        </transform><blackbody name="intensity" temperature="4000"/></emitter>
    <emitter type="directional"><vector name="direction" x="0" y="0" z="-1"/>
        <spectrum name="irradiance" value="400:1, 700:2"/></emitter>
    <emitter type="envmap"><string name="filename" value="env.exr"/>
        <float name="gamma" value="2.2"/></emitter>
    <alias id="mix" as="mix2"/>
    <shape type="sphere"><float name="radius" value="0.1"/><ref id="mix2"/></shape>
"""


def test_rarer_plugins_load_and_render(mi, tmp_path):
    mi.Bitmap(np.full((4, 4, 3), 0.5, dtype=np.float32)).write(str(tmp_path / "env.exr"))
    mi.Bitmap(np.full((4, 4, 3), 128, dtype=np.uint8)).write(str(tmp_path / "tex.png"))
    (tmp_path / "tri.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    tr = translate_legacy(legacy(tmp_path, EXOTIC, version="0.5.0"))
    lines = [int(w.split(":")[1]) for w in tr.warnings]
    assert lines == sorted(lines)
    for words in (("irrcache", "volpath"), ("halton", "ldsampler"), ("ldrfilm", "hdrfilm"),
                  ("Ketchup",), ("mixturebsdf",), ("'as' -> 'beckmann'",), ("difftrans",),
                  ("vertexcolors", "mesh_attribute"), ("hk",), ("animation", "first keyframe"),
                  ("blackbody", "rgb"), ("envmap", "gamma", "dropped")):
        warned(tr, *words)
    root = ET.fromstring(tr.xml)
    bump = root.find("bsdf[@id='bumpy']")
    assert value(bump, "scale") == "5" and bump.find("texture").get("type") == "bitmap"
    assert root.find("bsdf[@id='mix']").get("type") == "blendbsdf"
    assert root.find("bsdf[@id='mix2']") is not None
    assert tr.assets == sorted(tmp_path.resolve() / n for n in ("env.exr", "tex.png", "tri.obj"))
    out = tmp_path / "m3.xml"
    out.write_text(tr.xml)
    img = np.array(mi.render(mi.load_file(str(out)), spp=4))
    assert img.shape == (12, 16, 3) and np.isfinite(img).all() and img.mean() > 0


# the shared 0.6 scenes ----------------------------------------------------------------------

def stage(src: Path, tmp_path: Path, xml: str) -> Path:
    """Write ``xml`` where the source scene is, as seen through links to its files."""
    folder = tmp_path / src.parent.name
    folder.mkdir(exist_ok=True)
    for entry in src.parent.iterdir():
        if entry.suffix != ".xml" and not (folder / entry.name).exists():
            os.symlink(entry, folder / entry.name)
    out = folder / src.name
    out.write_text(xml)
    return out


def shrink(xml: str, width: int) -> str:
    """The same scene at ``width`` pixels across (same aspect), path tracing to depth 6."""
    root = ET.fromstring(xml)
    film = root.find("sensor/film")
    w_el = next(c for c in film if c.get("name") == "width")
    h_el = next(c for c in film if c.get("name") == "height")
    aspect = int(h_el.get("value")) / int(w_el.get("value"))
    w_el.set("value", str(width))
    h_el.set("value", str(max(1, round(width * aspect))))
    integ = root.find("integrator")
    integ.set("type", "path")
    for c in list(integ):
        integ.remove(c)
    integ.append(ET.Element("integer", {"name": "max_depth", "value": "6"}))
    return ET.tostring(root, encoding="unicode")


def test_shared_scene_loads(mi, tmp_path, shared_scene_file):
    src = shared_scene_file
    assert is_legacy_xml(src)
    tr = translate_legacy(src, missing_textures="grey")  # some variants lack their textures
    assert tr.warnings and all(w.startswith(f"{src.name}:") for w in tr.warnings)
    assert tr.assets == sorted(set(tr.assets)) and all(p.is_absolute() for p in tr.assets)
    assert all(p.exists() for p in tr.assets)
    if src.name != "scene.xml":
        mi.load_file(str(stage(src, tmp_path, tr.xml)))
        return
    scene = mi.load_file(str(stage(src, tmp_path, shrink(tr.xml, 48))))
    img = np.array(mi.render(scene, spp=4))
    assert img.shape[1] == 48 and np.isfinite(img).all()
    assert img.min() >= 0 and img.max() > 0.01


def test_shared_scene_warnings(shared_scenes):
    lamp = translate_legacy(shared_scenes / "veach-lamp" / "scene.xml")
    warned(lamp, "ward", "roughconductor")
    warned(lamp, "sppm", "'path'", "max_depth 6")
    torus = translate_legacy(shared_scenes / "torus" / "scene.xml")
    warned(torus, "sunsky", "sun_aperture")
    warned(torus, "dielectric", "roughdielectric")
    sponza = translate_legacy(shared_scenes / "sponza" / "scene.xml")
    warned(sponza, "phong")
    warned(sponza, "maxSmoothAngle 40", "file's own vertex normals")
    living = translate_legacy(shared_scenes / "living-room" / "scene.xml")
    warned(living, "roughdiffuse")
    warned(living, "trilinear")
    warned(living, "hdrfilm", "gamma")
    root = ET.fromstring(living.xml)
    assert root.find("emitter").get("type") == "envmap"
    assert (shared_scenes / "living-room" / "textures" / "Sky 19.exr").resolve() in living.assets
