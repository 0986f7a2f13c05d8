"""SceneBuilder: the small vocabulary the procedural base scenes are written in.

A builder collects a camera, materials, shapes and lights into a ``SceneDesc`` and writes the
mesh and texture assets it needs into its folder (``meshes/*.ply``, ``textures/*.png``). Geometry
comes from trimesh (or analytic Mitsuba shapes); everything is deterministic. Units are metres,
+y is up, radiance in W / (m^2 sr).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import trimesh

from pipeline.scenegen.textures import make_texture, write_texture
from pipeline.scenes.model import RGB, Plugin, Ref, SceneDesc, Transform, Vec, look_at, up_for
from pipeline.scenes.ply import write_ply

Vec3 = Sequence[float]


def _rgb(c: float | Vec3) -> RGB:
    if np.isscalar(c):
        return RGB((float(c),) * 3)
    r, g, b = (float(x) for x in c)  # type: ignore[union-attr]
    return RGB((r, g, b))


def box_uvs(mesh: trimesh.Trimesh, scale: float = 1.0) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                                np.ndarray]:
    """Unwelded vertices with flat normals and box-projected UVs (``scale`` UV units per metre)."""
    tri = mesh.vertices[mesh.faces]  # (F, 3, 3)
    n = mesh.face_normals
    axis = np.abs(n).argmax(1)
    keep = np.array([[1, 2], [0, 2], [0, 1]])[axis]  # drop the dominant axis
    uv = np.take_along_axis(tri, keep[:, None, :].repeat(3, 1), axis=2) * scale
    verts = tri.reshape(-1, 3)
    faces = np.arange(len(verts)).reshape(-1, 3)
    normals = np.repeat(n, 3, axis=0)
    return verts, faces, normals, uv.reshape(-1, 2)


class SceneBuilder:
    """Collects a scene; ``build()`` returns it with its assets written under ``out_dir``."""

    def __init__(self, out_dir: str | Path, texture_seed: int = 0) -> None:
        self.out_dir = Path(out_dir)
        self.root = Plugin("scene", "scene")
        self._names: set[str] = set()
        self._texture_rng = np.random.default_rng(texture_seed)
        self.root.children.append(Plugin("integrator", "path", props={"max_depth": 8}))

    def _unique(self, name: str) -> str:
        if name in self._names:
            raise ValueError(f"duplicate name {name!r} in a base scene")
        self._names.add(name)
        return name

    # camera ----------------------------------------------------------------------------------
    def camera(self, origin: Vec3, target: Vec3, up: Vec3 = (0, 1, 0), fov: float = 45.0,
               width: int = 64, height: int = 64) -> None:
        """A perspective camera; ``fov`` is horizontal, in degrees."""
        film = Plugin("film", "hdrfilm", props={
            "width": int(width), "height": int(height), "rfilter": Plugin("rfilter", "box")})
        sampler = Plugin("sampler", "independent", props={"sample_count": 16})
        self.root.children.append(Plugin("sensor", "perspective", props={
            "fov": float(fov), "fov_axis": "x", "near_clip": 0.01, "far_clip": 1000.0,
            "to_world": Transform(look_at(origin, target, up)),
            "film": film, "sampler": sampler}))

    # materials -------------------------------------------------------------------------------
    def _material(self, id: str, bsdf: Plugin, twosided: bool) -> str:
        self._unique(id)
        if twosided:
            bsdf = Plugin("bsdf", "twosided", id, children=[bsdf])
        else:
            bsdf.id = id
        self.root.children.append(bsdf)
        return id

    def texture(self, pattern: str, size: int = 256, uv_scale: float = 1.0) -> Plugin:
        """A procedural bitmap texture (written to textures/), for a reflectance property."""
        name = f"textures/{pattern}_{len(list(self.out_dir.glob('textures/*'))):02d}.png"
        write_texture(self.out_dir / name, make_texture(pattern, self._texture_rng, size))
        props: dict = {"filename": name, "filter_type": "bilinear"}
        if uv_scale != 1.0:
            props["to_uv"] = Transform(np.diag([uv_scale, uv_scale, 1.0, 1.0]))
        return Plugin("texture", "bitmap", props=props)

    def diffuse(self, id: str, reflectance: float | Vec3 | Plugin = 0.6,
                twosided: bool = True) -> str:
        r = reflectance if isinstance(reflectance, Plugin) else _rgb(reflectance)
        return self._material(id, Plugin("bsdf", "diffuse", props={"reflectance": r}), twosided)

    def plastic(self, id: str, reflectance: float | Vec3 | Plugin = 0.5, alpha: float = 0.1,
                twosided: bool = True) -> str:
        r = reflectance if isinstance(reflectance, Plugin) else _rgb(reflectance)
        return self._material(id, Plugin("bsdf", "roughplastic", props={
            "diffuse_reflectance": r, "alpha": float(alpha), "int_ior": 1.49,
            "distribution": "ggx"}), twosided)

    def conductor(self, id: str, material: str = "Al", alpha: float = 0.1,
                  twosided: bool = True) -> str:
        if alpha <= 0:
            bsdf = Plugin("bsdf", "conductor", props={"material": material})
        else:
            bsdf = Plugin("bsdf", "roughconductor", props={
                "material": material, "alpha": float(alpha), "distribution": "ggx"})
        return self._material(id, bsdf, twosided)

    def dielectric(self, id: str, ior: float = 1.5, alpha: float = 0.0) -> str:
        if alpha <= 0:
            bsdf = Plugin("bsdf", "dielectric", props={"int_ior": float(ior)})
        else:
            bsdf = Plugin("bsdf", "roughdielectric", props={
                "int_ior": float(ior), "alpha": float(alpha), "distribution": "ggx"})
        return self._material(id, bsdf, twosided=False)

    # shapes ------------------------------------------------------------------------------------
    def _shape(self, shape: Plugin, material: str, emitter: float | Vec3 | None) -> Plugin:
        shape.children.append(Ref(material))
        if emitter is not None:
            shape.children.append(Plugin("emitter", "area", props={"radiance": _rgb(emitter)}))
        self.root.children.append(shape)
        return shape

    def mesh(self, name: str, mesh: trimesh.Trimesh, material: str, *,
             emitter: float | Vec3 | None = None, uv_scale: float = 1.0) -> Plugin:
        """A triangle mesh in world coordinates, flat-shaded, with box-projected UVs."""
        self._unique(name)
        v, f, n, uv = box_uvs(mesh, uv_scale)
        path = f"meshes/{name}.ply"
        write_ply(self.out_dir / path, v, f, n, uv)
        return self._shape(Plugin("shape", "ply", name, props={"filename": path}), material,
                           emitter)

    def box(self, name: str, lo: Vec3, hi: Vec3, material: str, **kw) -> Plugin:
        lo, hi = np.asarray(lo, float), np.asarray(hi, float)
        m = trimesh.creation.box(extents=hi - lo)
        m.apply_translation((lo + hi) / 2)
        return self.mesh(name, m, material, **kw)

    def sphere(self, name: str, center: Vec3, radius: float, material: str, *,
               emitter: float | Vec3 | None = None) -> Plugin:
        self._unique(name)
        shape = Plugin("shape", "sphere", name, props={
            "center": Vec("point", tuple(float(x) for x in center)), "radius": float(radius)})
        return self._shape(shape, material, emitter)

    def rectangle(self, name: str, center: Vec3, normal: Vec3, size: tuple[float, float],
                  material: str, *, emitter: float | Vec3 | None = None,
                  up: Vec3 | None = None) -> Plugin:
        """A one-sided rectangle (``size`` = full width, height) facing ``normal``."""
        self._unique(name)
        c, n = np.asarray(center, float), np.asarray(normal, float)
        n = n / np.linalg.norm(n)
        frame = look_at(c, c + n, up if up is not None else up_for(n))
        m = frame @ np.diag([size[0] / 2, size[1] / 2, 1.0, 1.0])
        return self._shape(Plugin("shape", "rectangle", name, props={"to_world": Transform(m)}),
                           material, emitter)

    # lights ------------------------------------------------------------------------------------
    def point_light(self, position: Vec3, intensity: float | Vec3) -> None:
        self.root.children.append(Plugin("emitter", "point", props={
            "position": Vec("point", tuple(float(x) for x in position)),
            "intensity": _rgb(intensity)}))

    def spot_light(self, origin: Vec3, target: Vec3, intensity: float | Vec3,
                   cutoff_angle: float = 30.0, beam_width: float = 20.0) -> None:
        self.root.children.append(Plugin("emitter", "spot", props={
            "to_world": Transform(look_at(origin, target, up_for(np.subtract(target, origin)))),
            "intensity": _rgb(intensity), "cutoff_angle": float(cutoff_angle),
            "beam_width": float(beam_width)}))

    def sun(self, direction: Vec3, irradiance: float | Vec3) -> None:
        """A directional light travelling along ``direction``."""
        self.root.children.append(Plugin("emitter", "directional", props={
            "direction": Vec("vector", tuple(float(x) for x in direction)),
            "irradiance": _rgb(irradiance)}))

    def sky(self, radiance: float | Vec3) -> None:
        """A constant environment."""
        self.root.children.append(Plugin("emitter", "constant", props={
            "radiance": _rgb(radiance)}))

    def build(self) -> SceneDesc:
        if not any(p.tag == "sensor" for p in self.root.children if isinstance(p, Plugin)):
            raise ValueError("a base scene needs a camera")
        return SceneDesc(self.root, self.out_dir.resolve())


    # additions for the base-scene registry (pipeline.scenegen.base) ----------------------------
    # The film size of ``view`` cameras: set by ``build_base_scene`` so scene functions never
    # hard-code a resolution.
    film_width: int = 64
    film_height: int = 64

    def set_film(self, width: int, height: int) -> None:
        """The film size that ``view`` gives the camera."""
        if int(width) < 1 or int(height) < 1:
            raise ValueError(f"film size must be positive, got {width} x {height}")
        self.film_width, self.film_height = int(width), int(height)

    def view(self, origin: Vec3, target: Vec3, fov: float = 45.0, up: Vec3 = (0, 1, 0)) -> None:
        """``camera`` with the film size of ``set_film``."""
        self.camera(origin, target, up=up, fov=fov, width=self.film_width,
                    height=self.film_height)

    def boxes(self, name: str, extents: Sequence[tuple[Vec3, Vec3]], material: str,
              **kw) -> Plugin:
        """Several axis-aligned boxes ``(lo, hi)`` as one mesh (stairs, shelves, furniture)."""
        parts = []
        for lo, hi in extents:
            lo, hi = np.asarray(lo, float), np.asarray(hi, float)
            if np.any(hi <= lo):
                raise ValueError(f"{name}: empty box {lo.tolist()} .. {hi.tolist()}")
            m = trimesh.creation.box(extents=hi - lo)
            m.apply_translation((lo + hi) / 2)
            parts.append(m)
        return self.mesh(name, trimesh.util.concatenate(parts), material, **kw)

    def wall(self, name: str, lo: Vec3, hi: Vec3, material: str,
             holes: Sequence[tuple[Vec3, Vec3]] = (), **kw) -> Plugin:
        """A solid box ``lo .. hi`` with box-shaped ``holes`` cut out (doors, windows, slits).

        No CSG: the box is split on a grid at the hole boundaries and the cells outside every
        hole are kept, merged into runs along x, as one mesh.
        """
        lo, hi = np.asarray(lo, float), np.asarray(hi, float)
        hs = [(np.maximum(np.asarray(a, float), lo), np.minimum(np.asarray(b, float), hi))
              for a, b in holes]
        hs = [(a, b) for a, b in hs if np.all(b > a)]
        cuts = [np.unique(np.concatenate([[lo[k], hi[k]]] + [[a[k], b[k]] for a, b in hs]))
                for k in range(3)]
        cells: list[tuple[Vec3, Vec3]] = []
        for z0, z1 in zip(cuts[2][:-1], cuts[2][1:], strict=True):
            for y0, y1 in zip(cuts[1][:-1], cuts[1][1:], strict=True):
                run: list[float] | None = None  # [x0, x1] of the current solid run
                for x0, x1 in zip(cuts[0][:-1], cuts[0][1:], strict=True):
                    c = np.array([(x0 + x1) / 2, (y0 + y1) / 2, (z0 + z1) / 2])
                    solid = not any(np.all((c > a) & (c < b)) for a, b in hs)
                    if solid and run is not None:
                        run[1] = x1
                    elif solid:
                        run = [x0, x1]
                    else:
                        if run is not None:
                            cells.append(((run[0], y0, z0), (run[1], y1, z1)))
                        run = None
                if run is not None:
                    cells.append(((run[0], y0, z0), (run[1], y1, z1)))
        return self.boxes(name, cells, material, **kw)

    def box_rotated(self, name: str, center: Vec3, size: Vec3, yaw_deg: float, material: str,
                    **kw) -> Plugin:
        """A box of full ``size`` centred at ``center``, turned ``yaw_deg`` about +y."""
        m = trimesh.creation.box(extents=np.asarray(size, float))
        m.apply_transform(trimesh.transformations.rotation_matrix(np.radians(yaw_deg),
                                                                  [0, 1, 0]))
        m.apply_translation(np.asarray(center, float))
        return self.mesh(name, m, material, **kw)

    def cylinder(self, name: str, p0: Vec3, p1: Vec3, radius: float, material: str,
                 sections: int = 24, **kw) -> Plugin:
        """A capped cylinder mesh from ``p0`` to ``p1`` (flat-shaded facets)."""
        m = trimesh.creation.cylinder(radius=float(radius), sections=int(sections),
                                      segment=np.array([p0, p1], float))
        return self.mesh(name, m, material, **kw)

    def frustum(self, name: str, base: Vec3, r_bottom: float, r_top: float, height: float,
                material: str, sections: int = 24, **kw) -> Plugin:
        """An open truncated cone (a lamp shade) standing on ``base``, axis +y, no caps.

        Give it a two-sided material: both faces are seen.
        """
        t = np.linspace(0, 2 * np.pi, int(sections), endpoint=False)
        ring = np.stack([np.cos(t), np.zeros_like(t), np.sin(t)], -1)
        b = np.asarray(base, float)
        v = np.concatenate([b + r_bottom * ring, b + [0, height, 0] + r_top * ring])
        n = len(t)
        i = np.arange(n)
        j = (i + 1) % n
        f = np.concatenate([np.stack([i, n + j, j], -1), np.stack([i, n + i, n + j], -1)])
        return self.mesh(name, trimesh.Trimesh(v, f, process=False), material, **kw)

    def envmap(self, name: str, image: np.ndarray, scale: float = 1.0) -> None:
        """A lat-long environment (row 0 = zenith, +y up) written to ``textures/<name>.exr``."""
        self._unique(name)
        path = f"textures/{name}.exr"
        write_texture(self.out_dir / path, image)
        self.root.children.append(Plugin("emitter", "envmap", name, props={
            "filename": path, "scale": float(scale)}))


def sky_gradient(zenith: Vec3, horizon: Vec3, ground: Vec3, width: int = 64) -> np.ndarray:
    """A lat-long sky image: ``zenith`` blending to ``horizon`` at the horizon, ``ground`` below.

    For ``SceneBuilder.envmap``; deterministic, (width/2, width, 3) linear RGB.
    """
    h = width // 2
    theta = (np.arange(h) + 0.5) / h * np.pi  # 0 at the zenith
    up = np.cos(theta)[:, None]
    z, hz, g = (np.asarray(c, float) for c in (zenith, horizon, ground))
    t = np.clip(up, 0, 1) ** 0.5
    sky = hz * (1 - t) + z * t
    rgb = np.where(up > 0, sky, g * np.ones(3))
    return np.repeat(rgb[:, None, :], width, axis=1)
