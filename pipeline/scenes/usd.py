"""USD for scene trees (usd-core): geometry, transforms, material bindings, lights, camera.

Writing makes a stage that other tools open as they would any USD scene: ``UsdGeom.Mesh`` prims
with points, normals, UVs and transforms, ``UsdPreviewSurface`` materials bound to them, ``UsdLux``
lights (``MeshLightAPI`` on emitting meshes, dome, distant, sphere), a ``UsdGeom.Camera``. The
whole Mitsuba tree is also kept in the layer's custom data, so our own USD files read back exactly.

Reading a USD file written elsewhere maps those same schemas back to Mitsuba plugins (meshes are
written as PLY beside the scene) and lists every approximation as a warning.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.errors import InputError
from pipeline.scenes.meshes import shape_mesh
from pipeline.scenes.model import (
    RGB,
    Plugin,
    Ref,
    SceneDesc,
    Spectrum,
    Transform,
    Vec,
    camera_frame,
    look_at,
    plugin_from_json,
    plugin_to_json,
    up_for,
)
from pipeline.scenes.ply import write_ply
from pipeline.storage.atomic import tmp_sibling

SCENE_KEY = "mitsuba:scene"
# Mitsuba cameras look along +z with +y up and +x to the left; USD cameras look along -z with +x
# to the right: a half turn about y maps one onto the other.
_CAMERA_FLIP = np.diag([-1.0, 1.0, -1.0, 1.0])


def _prim_name(s: str, used: set[str]) -> str:
    name = "".join(c if c.isalnum() or c == "_" else "_" for c in s) or "prim"
    if name[0].isdigit():
        name = "_" + name
    base, k = name, 1
    while name in used:
        name, k = f"{base}_{k}", k + 1
    used.add(name)
    return name


def _gf_matrix(m: np.ndarray):
    from pxr import Gf

    return Gf.Matrix4d(np.asarray(m, dtype=np.float64).T.tolist())  # USD: row vectors


def _colour(v: Any) -> tuple[float, float, float] | None:
    if isinstance(v, RGB):
        return tuple(float(x) for x in v.value)  # type: ignore[return-value]
    if isinstance(v, Spectrum) and not isinstance(v.value, str):
        return (float(v.value),) * 3
    if isinstance(v, (int, float)) and not isinstance(v, bool):
        return (float(v),) * 3
    return None


def _surface(stage, path: str, bsdf: Plugin, scene: SceneDesc) -> Any:
    """A UsdPreviewSurface approximating ``bsdf`` (the exact plugin is in the layer data)."""
    from pxr import Sdf, UsdShade

    inner = bsdf
    while inner.type in ("twosided", "mask", "bumpmap", "normalmap") and inner.children:
        c = scene.resolve(inner.children[0])
        if c is None:
            break
        inner = c
    mat = UsdShade.Material.Define(stage, path)
    shader = UsdShade.Shader.Define(stage, f"{path}/Surface")
    shader.CreateIdAttr("UsdPreviewSurface")
    refl = inner.props.get("reflectance", inner.props.get("diffuse_reflectance"))
    colour = _colour(refl)
    if isinstance(refl, Plugin) and refl.type == "bitmap":
        tex = UsdShade.Shader.Define(stage, f"{path}/Texture")
        tex.CreateIdAttr("UsdUVTexture")
        tex.CreateInput("file", Sdf.ValueTypeNames.Asset).Set(str(refl.props.get("filename", "")))
        st = UsdShade.Shader.Define(stage, f"{path}/UV")
        st.CreateIdAttr("UsdPrimvarReader_float2")
        st.CreateInput("varname", Sdf.ValueTypeNames.Token).Set("st")
        tex.CreateInput("st", Sdf.ValueTypeNames.Float2).ConnectToSource(
            st.ConnectableAPI(), "result")
        shader.CreateInput("diffuseColor", Sdf.ValueTypeNames.Color3f).ConnectToSource(
            tex.ConnectableAPI(), "rgb")
    elif colour is not None:
        shader.CreateInput("diffuseColor", Sdf.ValueTypeNames.Color3f).Set(colour)
    alpha = inner.props.get("alpha")
    rough = math.sqrt(float(alpha)) if isinstance(alpha, (int, float)) else (
        1.0 if inner.type == "diffuse" else 0.0)
    shader.CreateInput("roughness", Sdf.ValueTypeNames.Float).Set(rough)
    metallic = 1.0 if "conductor" in inner.type else 0.0
    shader.CreateInput("metallic", Sdf.ValueTypeNames.Float).Set(metallic)
    if "dielectric" in inner.type:
        shader.CreateInput("opacity", Sdf.ValueTypeNames.Float).Set(0.0)
        shader.CreateInput("ior", Sdf.ValueTypeNames.Float).Set(
            float(inner.props.get("int_ior", 1.5)) if isinstance(
                inner.props.get("int_ior", 1.5), (int, float)) else 1.5)
    mat.CreateSurfaceOutput().ConnectToSource(shader.ConnectableAPI(), "surface")
    mat.GetPrim().SetCustomDataByKey("mitsuba:type", inner.type)
    return mat


def write_usd(scene: SceneDesc, path: str | Path) -> None:
    """Write ``scene`` as USD (``.usda`` text or ``.usdc``), atomically; assets stay where the
    tree's relative file names point (the USD file should sit in ``scene.base_dir``)."""
    from pxr import Gf, Sdf, Usd, UsdGeom, UsdLux, UsdShade, Vt

    path = Path(path)
    tmp = tmp_sibling(path).with_suffix(path.suffix)
    stage = Usd.Stage.CreateNew(str(tmp))
    try:
        sensor = scene.sensor()
        up_axis = UsdGeom.Tokens.y
        if sensor is not None and isinstance(sensor.props.get("to_world"), Transform):
            _, _, up = camera_frame(sensor.props["to_world"].matrix)
            up_axis = UsdGeom.Tokens.z if abs(up[2]) > abs(up[1]) else UsdGeom.Tokens.y
        UsdGeom.SetStageUpAxis(stage, up_axis)
        UsdGeom.SetStageMetersPerUnit(stage, 1.0)
        world = UsdGeom.Xform.Define(stage, "/World")
        stage.SetDefaultPrim(world.GetPrim())
        used: set[str] = set()

        if sensor is not None:
            cam = UsdGeom.Camera.Define(stage, "/World/Camera")
            m = sensor.props.get("to_world", Transform.identity()).matrix @ _CAMERA_FLIP
            cam.AddTransformOp().Set(_gf_matrix(m))
            w, h = scene.film_size() or (768, 576)
            fov = float(sensor.props.get("fov", 45.0))
            axis = sensor.props.get("fov_axis", "x")
            focal = 50.0
            span = 2 * focal * math.tan(math.radians(fov) / 2)
            hap, vap = (span, span * h / w) if axis != "y" else (span * w / h, span)
            cam.CreateFocalLengthAttr(focal)
            cam.CreateHorizontalApertureAttr(hap)
            cam.CreateVerticalApertureAttr(vap)
            clip = (float(sensor.props.get("near_clip", 0.01)),
                    float(sensor.props.get("far_clip", 10000.0)))
            cam.CreateClippingRangeAttr(Gf.Vec2f(*clip))

        looks: dict[int, Any] = {}
        for shape in scene.shapes():
            geo_name = _prim_name(shape.id or shape.type, used)
            prim_path = f"/World/Geometry/{geo_name}"
            data = shape_mesh(scene, shape)
            mesh = UsdGeom.Mesh.Define(stage, prim_path)
            mesh.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(data.vertices.astype(np.float32)))
            mesh.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(
                np.full(len(data.faces), 3, dtype=np.int32)))
            mesh.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(
                data.faces.astype(np.int32).ravel()))
            mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
            if data.normals is not None:
                mesh.CreateNormalsAttr(Vt.Vec3fArray.FromNumpy(data.normals.astype(np.float32)))
                mesh.SetNormalsInterpolation(UsdGeom.Tokens.vertex)
            if data.uvs is not None:
                pv = UsdGeom.PrimvarsAPI(mesh).CreatePrimvar(
                    "st", Sdf.ValueTypeNames.TexCoord2fArray, UsdGeom.Tokens.vertex)
                pv.Set(Vt.Vec2fArray.FromNumpy(data.uvs.astype(np.float32)))
            if isinstance(shape.props.get("to_world"), Transform):
                mesh.AddTransformOp().Set(_gf_matrix(shape.props["to_world"].matrix))
            bsdf = scene.shape_bsdf(shape)
            if bsdf is not None:
                key = id(bsdf)
                if key not in looks:
                    look = _prim_name(bsdf.id or f"{geo_name}_material", used)
                    looks[key] = _surface(stage, f"/World/Looks/{look}", bsdf, scene)
                UsdShade.MaterialBindingAPI.Apply(mesh.GetPrim()).Bind(looks[key])
            emitter = scene.shape_emitter(shape)
            if emitter is not None:
                UsdLux.MeshLightAPI.Apply(mesh.GetPrim())
                light = UsdLux.LightAPI(mesh.GetPrim())
                c = _colour(emitter.props.get("radiance")) or (1.0, 1.0, 1.0)
                light.CreateIntensityAttr(max(c))
                light.CreateColorAttr(Gf.Vec3f(*(x / max(max(c), 1e-30) for x in c)))
            mesh.GetPrim().SetCustomDataByKey("mitsuba:type", shape.type)

        for emitter, owner in scene.emitters():
            if owner is not None:
                continue
            name = _prim_name(emitter.id or emitter.type, used)
            lp = f"/World/Lights/{name}"
            t = emitter.type
            tw = emitter.props.get("to_world")
            if t in ("envmap", "constant"):
                light = UsdLux.DomeLight.Define(stage, lp)
                if t == "envmap":
                    light.CreateTextureFileAttr(str(emitter.props.get("filename", "")))
                    light.CreateIntensityAttr(float(emitter.props.get("scale", 1.0)))
                else:
                    c = _colour(emitter.props.get("radiance")) or (1.0, 1.0, 1.0)
                    light.CreateIntensityAttr(max(c))
                    light.CreateColorAttr(Gf.Vec3f(*(x / max(max(c), 1e-30) for x in c)))
            elif t in ("directional", "sunsky", "sun"):
                light = UsdLux.DistantLight.Define(stage, lp)
                d = emitter.props.get("direction", emitter.props.get("sun_direction"))
                if isinstance(d, Vec):
                    # Mitsuba: `direction` is where the light travels, `sun_direction` points
                    # at the sun. A distant light shines along its local -z.
                    travel = np.asarray(d.value) * (1.0 if t == "directional" else -1.0)
                    m = look_at((0, 0, 0), -travel, up_for(travel))
                    light.AddTransformOp().Set(_gf_matrix(m))
                c = _colour(emitter.props.get("irradiance")) or (1.0, 1.0, 1.0)
                light.CreateIntensityAttr(max(c))
            else:  # point, spot and anything else: a small sphere light at its position
                light = UsdLux.SphereLight.Define(stage, lp)
                pos = emitter.props.get("position")
                m = tw.matrix if isinstance(tw, Transform) else np.eye(4)
                if isinstance(pos, Vec):
                    m = m.copy()
                    m[:3, 3] = pos.value
                light.AddTransformOp().Set(_gf_matrix(m))
                light.CreateRadiusAttr(0.0)
                light.CreateTreatAsPointAttr(True)
                c = _colour(emitter.props.get("intensity")) or (1.0, 1.0, 1.0)
                light.CreateIntensityAttr(max(c))
                if t == "spot":
                    shaping = UsdLux.ShapingAPI.Apply(light.GetPrim())
                    shaping.CreateShapingConeAngleAttr(float(emitter.props.get("cutoff_angle", 20)))
            light.GetPrim().SetCustomDataByKey("mitsuba:type", t)

        stage.GetRootLayer().customLayerData = {
            SCENE_KEY: json.dumps(plugin_to_json(scene.root))}
        stage.GetRootLayer().Save()
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


# reading --------------------------------------------------------------------------------------

def _xf(prim) -> np.ndarray:
    from pxr import Usd, UsdGeom

    m = UsdGeom.Xformable(prim).ComputeLocalToWorldTransform(Usd.TimeCode.Default())
    return np.array(m, dtype=np.float64).T  # column-vector convention


def _input(shader, name: str) -> tuple[Any, str | None]:
    """(value, connected texture file or None) of a UsdPreviewSurface input."""
    from pxr import UsdShade

    inp = shader.GetInput(name)
    if not inp:
        return None, None
    if inp.HasConnectedSource():
        src = inp.GetConnectedSource()[0]
        tex = UsdShade.Shader(src.GetPrim())
        f = tex.GetInput("file")
        if f and f.Get() is not None:
            return None, f.Get().path
        return None, None
    return inp.Get(), None


def _light_scale(light) -> float:
    intensity = light.GetIntensityAttr().Get() or 1.0
    exposure = light.GetExposureAttr().Get() or 0.0
    return float(intensity) * 2.0 ** float(exposure)


def _light_colour(light, warnings: list[str], where: str) -> RGB:
    c = light.GetColorAttr().Get()
    c = (1.0, 1.0, 1.0) if c is None else tuple(float(x) for x in c)
    if light.GetEnableColorTemperatureAttr().Get():
        warnings.append(f"{where}: colour temperature ignored (colour used as is)")
    s = _light_scale(light)
    return RGB(tuple(s * x for x in c))


def _material_from_usd(prim, mat_cache: dict, root: Plugin, usd_dir: Path,
                       warnings: list[str]) -> tuple[str, RGB | None]:
    """The id of a Mitsuba BSDF for the material bound to ``prim`` (+ its emission, if any)."""
    from pxr import UsdShade

    mat, _ = UsdShade.MaterialBindingAPI(prim).ComputeBoundMaterial()
    key = str(mat.GetPath()) if mat else "__default__"
    if key in mat_cache:
        return mat_cache[key]
    emission = None
    bsdf = Plugin("bsdf", "diffuse", props={"reflectance": RGB((0.5, 0.5, 0.5))})
    shader = mat.ComputeSurfaceSource()[0] if mat else None
    if shader and shader.GetIdAttr().Get() == "UsdPreviewSurface":
        colour, tex = _input(shader, "diffuseColor")
        refl: Any = RGB(tuple(float(x) for x in colour)) if colour is not None else RGB((0.18,) * 3)
        if tex:
            p = (usd_dir / tex).resolve()
            refl = Plugin("texture", "bitmap", props={"filename": str(p)})
        rough = _input(shader, "roughness")[0]
        rough = 0.5 if rough is None else float(rough)
        metallic = float(_input(shader, "metallic")[0] or 0.0)
        opacity = _input(shader, "opacity")[0]
        opacity = 1.0 if opacity is None else float(opacity)
        ior = float(_input(shader, "ior")[0] or 1.5)
        alpha = max(rough * rough, 1e-3)
        if opacity < 0.5:
            bsdf = Plugin("bsdf", "roughdielectric" if rough > 0.05 else "dielectric",
                          props={"int_ior": ior} | ({"alpha": alpha} if rough > 0.05 else {}))
            warnings.append(f"{mat.GetPath()}: opacity {opacity} read as a dielectric")
        elif metallic >= 0.5:
            spec = refl if isinstance(refl, RGB) else RGB((0.9, 0.9, 0.9))
            bsdf = Plugin("bsdf", "roughconductor", props={
                "material": "none", "specular_reflectance": spec, "alpha": alpha})
            if metallic < 1.0:
                warnings.append(f"{mat.GetPath()}: metallic {metallic} rounded to a conductor")
        elif rough < 0.9:
            bsdf = Plugin("bsdf", "roughplastic", props={
                "diffuse_reflectance": refl, "alpha": alpha, "int_ior": ior})
        else:
            bsdf = Plugin("bsdf", "diffuse", props={"reflectance": refl})
        emissive, _ = _input(shader, "emissiveColor")
        if emissive is not None and max(float(x) for x in emissive) > 0:
            emission = RGB(tuple(float(x) for x in emissive))
    elif mat:
        warnings.append(f"{mat.GetPath()}: no UsdPreviewSurface: read as grey diffuse")
    bsdf = Plugin("bsdf", "twosided", children=[bsdf]) if "dielectric" not in bsdf.type else bsdf
    bsdf.id = f"mat_{len(mat_cache)}"
    root.children.append(bsdf)
    mat_cache[key] = (bsdf.id, emission)
    return mat_cache[key]


def _triangulate(counts: np.ndarray, indices: np.ndarray) -> np.ndarray:
    """Fan-triangulate USD polygons."""
    tris = []
    start = 0
    for c in counts:
        poly = indices[start:start + c]
        tris.extend([poly[0], poly[i], poly[i + 1]] for i in range(1, c - 1))
        start += c
    return np.asarray(tris, dtype=np.int64).reshape(-1, 3)


def read_usd(path: str | Path, out_dir: str | Path | None = None) -> tuple[SceneDesc, list[str]]:
    """Read a USD file. Ours come back exactly; others are mapped (meshes written as PLY under
    ``out_dir``/meshes, default: beside the USD file) with a warning per approximation."""
    from pxr import Usd, UsdGeom, UsdLux

    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such USD file")
    try:
        stage = Usd.Stage.Open(str(path))
    except Exception as e:
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise InputError(f"{path}: cannot open USD: {first}") from None
    data = stage.GetRootLayer().customLayerData.get(SCENE_KEY)
    if data:
        return SceneDesc(plugin_from_json(json.loads(data)), path.parent.resolve()), []

    out = Path(out_dir) if out_dir is not None else path.parent
    warnings: list[str] = []
    root = Plugin("scene", "scene", children=[Plugin("integrator", "path",
                                                      props={"max_depth": 8})])
    mats: dict = {}
    used: set[str] = set()
    camera_done = False
    for prim in stage.Traverse():
        where = f"{path}:{prim.GetPath()}"
        if prim.IsA(UsdGeom.Camera) and not camera_done:
            cam = UsdGeom.Camera(prim)
            f = float(cam.GetFocalLengthAttr().Get() or 50.0)
            hap = float(cam.GetHorizontalApertureAttr().Get() or 20.955)
            vap = float(cam.GetVerticalApertureAttr().Get() or 15.2908)
            fov = math.degrees(2 * math.atan(hap / (2 * f)))
            width = 256
            height = max(1, round(width * vap / hap))
            root.children.append(Plugin("sensor", "perspective", props={
                "fov": fov, "fov_axis": "x", "to_world": Transform(_xf(prim) @ _CAMERA_FLIP),
                "film": Plugin("film", "hdrfilm", props={
                    "width": width, "height": height, "rfilter": Plugin("rfilter", "box")}),
                "sampler": Plugin("sampler", "independent", props={"sample_count": 16})}))
            camera_done = True
        elif prim.IsA(UsdGeom.Mesh):
            mesh = UsdGeom.Mesh(prim)
            pts = np.asarray(mesh.GetPointsAttr().Get() or [], dtype=np.float64).reshape(-1, 3)
            counts = np.asarray(mesh.GetFaceVertexCountsAttr().Get() or [], dtype=np.int64)
            idx = np.asarray(mesh.GetFaceVertexIndicesAttr().Get() or [], dtype=np.int64)
            if len(pts) == 0 or len(counts) == 0:
                warnings.append(f"{where}: empty mesh skipped")
                continue
            m = _xf(prim)
            world = pts @ m[:3, :3].T + m[:3, 3]
            normals = None
            n = mesh.GetNormalsAttr().Get()
            if n is not None and len(n) == len(pts):
                nm = np.linalg.inv(m[:3, :3]).T
                normals = np.asarray(n, dtype=np.float64) @ nm.T
                normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-30)
            elif n is not None:
                warnings.append(f"{where}: face-varying normals dropped (flat shading)")
            uvs = None
            pv = UsdGeom.PrimvarsAPI(prim).GetPrimvar("st")
            if pv and pv.Get() is not None:
                if pv.GetInterpolation() == UsdGeom.Tokens.vertex and len(pv.Get()) == len(pts):
                    uvs = np.asarray(pv.Get(), dtype=np.float64)
                else:
                    warnings.append(f"{where}: UVs that are not per vertex dropped")
            name = _prim_name(prim.GetName(), used)
            rel = f"meshes/{name}.ply"
            write_ply(out / rel, world, _triangulate(counts, idx), normals, uvs)
            mat_id, emission = _material_from_usd(prim, mats, root, path.parent, warnings)
            shape = Plugin("shape", "ply", name, props={"filename": rel}, children=[Ref(mat_id)])
            if prim.HasAPI(UsdLux.MeshLightAPI):
                light = UsdLux.LightAPI(prim)
                emission = _light_colour(light, warnings, where)
            if emission is not None:
                shape.children.append(Plugin("emitter", "area", props={"radiance": emission}))
            root.children.append(shape)
        elif prim.IsA(UsdLux.DomeLight):
            light = UsdLux.DomeLight(prim)
            tex = light.GetTextureFileAttr().Get()
            if tex is not None and tex.path:
                root.children.append(Plugin("emitter", "envmap", props={
                    "filename": str((path.parent / tex.path).resolve()),
                    "scale": _light_scale(light)}))
                warnings.append(f"{where}: dome texture orientation taken as Mitsuba's envmap "
                                "convention")
            else:
                root.children.append(Plugin("emitter", "constant", props={
                    "radiance": _light_colour(light, warnings, where)}))
        elif prim.IsA(UsdLux.DistantLight):
            light = UsdLux.DistantLight(prim)
            d = -_xf(prim)[:3, 2]
            root.children.append(Plugin("emitter", "directional", props={
                "direction": Vec("vector", tuple(d / np.linalg.norm(d))),
                "irradiance": _light_colour(light, warnings, where)}))
            if light.GetAngleAttr().Get():
                warnings.append(f"{where}: angular size {light.GetAngleAttr().Get()} deg dropped "
                                "(Mitsuba's directional light is a delta)")
        elif prim.IsA(UsdLux.SphereLight):
            light = UsdLux.SphereLight(prim)
            c = _xf(prim)[:3, 3]
            r = float(light.GetRadiusAttr().Get() or 0.0)
            col = _light_colour(light, warnings, where)
            if r <= 0 or light.GetTreatAsPointAttr().Get():
                root.children.append(Plugin("emitter", "point", props={
                    "position": Vec("point", tuple(c)), "intensity": col}))
                warnings.append(f"{where}: sphere light of radius {r} read as a point light "
                                "with intensity = its intensity")
            else:
                mid = _material_from_usd(prim, mats, root, path.parent, warnings)[0]
                root.children.append(Plugin("shape", "sphere", _prim_name(prim.GetName(), used),
                                            props={"center": Vec("point", tuple(c)), "radius": r},
                                            children=[Ref(mid), Plugin("emitter", "area", props={
                                                "radiance": col})]))
        elif prim.IsA(UsdLux.RectLight) or prim.IsA(UsdLux.DiskLight):
            rect = prim.IsA(UsdLux.RectLight)
            light = UsdLux.RectLight(prim) if rect else UsdLux.DiskLight(prim)
            if rect:
                sx = float(light.GetWidthAttr().Get() or 1.0) / 2
                sy = float(light.GetHeightAttr().Get() or 1.0) / 2
            else:
                sx = sy = float(light.GetRadiusAttr().Get() or 0.5)
            # USD area lights emit along their -z; Mitsuba's rectangle and disk along +z.
            m = _xf(prim) @ np.diag([sx, -sy, -1.0, 1.0])
            mid = _material_from_usd(prim, mats, root, path.parent, warnings)[0]
            root.children.append(Plugin("shape", "rectangle" if rect else "disk",
                                        _prim_name(prim.GetName(), used),
                                        props={"to_world": Transform(m)},
                                        children=[Ref(mid), Plugin("emitter", "area", props={
                                            "radiance": _light_colour(light, warnings, where)})]))
        elif prim.IsA(UsdLux.BoundableLightBase) or prim.IsA(UsdLux.NonboundableLightBase):
            warnings.append(f"{where}: light type {prim.GetTypeName()} not translated")
        elif prim.IsA(UsdGeom.Gprim):
            warnings.append(f"{where}: geometry type {prim.GetTypeName()} not translated "
                            "(only meshes are)")
    if not camera_done:
        raise InputError(f"{path}: no camera (UsdGeom.Camera) in the stage")
    return SceneDesc(root, out.resolve()), warnings
