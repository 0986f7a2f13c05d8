"""Small real scenes written as Mitsuba 3 XML for tests (a box room with a light, a sphere)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pipeline.scenes.mitsuba_xml import write_xml
from pipeline.scenes.model import RGB, Plugin, Ref, SceneDesc, Transform, Vec, look_at
from pipeline.scenes.ply import write_ply


def small_room(folder: Path, *, light: float = 8.0, with_texture: bool = True,
               size: int = 24) -> Path:
    """A closed room (PLY walls), a textured floor, a sphere, a ceiling light; returns the XML."""
    import trimesh

    from pipeline.scenegen.textures import make_texture, write_texture

    folder.mkdir(parents=True, exist_ok=True)
    root = Plugin("scene", "scene", children=[Plugin("integrator", "path",
                                                      props={"max_depth": 6})])
    root.children.append(Plugin("sensor", "perspective", props={
        "fov": 60.0, "to_world": Transform(look_at((0, 1, 2.6), (0, 0.9, 0), (0, 1, 0))),
        "film": Plugin("film", "hdrfilm", props={"width": size, "height": size,
                                                 "rfilter": Plugin("rfilter", "box")})}))
    floor_refl = RGB((0.6, 0.6, 0.6))
    if with_texture:
        write_texture(folder / "textures" / "floor.png",
                      make_texture("checker", np.random.default_rng(0), 32))
        floor_refl = Plugin("texture", "bitmap", props={"filename": "textures/floor.png"})
    root.children += [
        Plugin("bsdf", "diffuse", "walls", props={"reflectance": RGB((0.7, 0.7, 0.7))}),
        Plugin("bsdf", "diffuse", "floor", props={"reflectance": floor_refl}),
        Plugin("bsdf", "roughplastic", "ball", props={"diffuse_reflectance": RGB((0.6, 0.2, 0.1)),
                                                     "alpha": 0.2}),
    ]
    room = trimesh.creation.box(extents=(3, 2.2, 6))
    room.apply_translation((0, 1.1, 0))
    room.invert()  # normals point into the room
    write_ply(folder / "meshes" / "room.ply", room.vertices, room.faces)
    # Flat shading: smooth vertex normals on a box let light leak through its walls.
    root.children.append(Plugin("shape", "ply", "room", props={
        "filename": "meshes/room.ply", "face_normals": True}, children=[Ref("walls")]))
    root.children.append(Plugin("shape", "rectangle", "floor_quad", props={
        "to_world": Transform(look_at((0, 0.001, 0), (0, 1, 0), (0, 0, 1))
                              @ np.diag([1.5, 3, 1, 1]))}, children=[Ref("floor")]))
    root.children.append(Plugin("shape", "sphere", "sphere", props={
        "center": Vec("point", (0.3, 0.4, -0.3)), "radius": 0.4}, children=[Ref("ball")]))
    root.children.append(Plugin("shape", "rectangle", "lamp", props={
        "to_world": Transform(look_at((0, 2.19, 0), (0, 0, 0), (0, 0, 1))
                              @ np.diag([0.4, 0.4, 1, 1]))},
        children=[Ref("walls"), Plugin("emitter", "area", props={"radiance": RGB((light,) * 3)})]))
    path = folder / "scene.xml"
    write_xml(SceneDesc(root, folder.resolve()), path)
    return path
