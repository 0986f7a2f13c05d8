"""The reference cache's key: what makes two references the same."""

from __future__ import annotations

import os
import shutil

from pipeline.eval.reference import reference_key, scene_digest


def test_the_key_follows_content_not_folder_or_modification_time(tmp_path):
    """The importer copies a scene's files into each run's folder: the same scene in another
    folder, with new modification times, has the same key; a changed byte of a mesh, another
    resolution or seed, does not."""
    a = tmp_path / "a"
    a.mkdir()
    (a / "scene.xml").write_text('<scene><shape type="ply"><string name="filename" '
                                 'value="m.ply"/></shape></scene>')
    (a / "m.ply").write_bytes(b"ply\n" + bytes(range(256)) * 64)
    b = tmp_path / "b"
    shutil.copytree(a, b)
    os.utime(b / "m.ply", ns=(1, 1))
    args = ((64, 48), 1024, 8, "llvm_ad_rgb", 11)
    def key_of(folder, *rest):
        return reference_key(scene_digest(folder / "scene.xml", [folder / "m.ply"]), *rest)

    key = key_of(a, *args)
    assert key_of(b, *args) == key
    data = bytearray((b / "m.ply").read_bytes())
    data[100] ^= 1
    (b / "m.ply").write_bytes(bytes(data))
    assert key_of(b, *args) != key
    assert key_of(a, (64, 49), *args[1:]) != key
    assert key_of(a, *args[:-1], 12) != key
