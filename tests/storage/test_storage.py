"""Atomic writes and EXR feature maps."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.storage import atomic_directory, atomic_write_json, read_exr, write_exr
from pipeline.storage.atomic import remove_stale_tmp
from pipeline.storage.exr import read_layer


def test_exr_round_trip_strided_and_layers(tmp_path):
    rng = np.random.default_rng(0)
    big = rng.random((8, 10, 6)).astype(np.float32) * 1e5  # above half range: stays float32
    strided = big[:, :, ::2]  # a strided view: written wrong by OpenEXR if not made contiguous
    depth = rng.random((8, 10)).astype(np.float32)
    feats = rng.random((8, 10, 7)).astype(np.float32)
    path = tmp_path / "f.exr"
    write_exr(path, {"radiance": strided, "depth.Z": depth, "feat": feats})
    ch = read_exr(path)
    assert set(ch) == {"radiance.R", "radiance.G", "radiance.B", "depth.Z"} | {
        f"feat.{i}" for i in range(7)}
    assert np.array_equal(read_layer(path, "radiance"), strided)
    assert np.array_equal(read_layer(path, "feat"), feats)
    assert np.array_equal(ch["depth.Z"], depth)
    assert ch["radiance.R"].dtype == np.float32


def test_exr_refuses_nan_and_half_overflow(tmp_path):
    a = np.ones((4, 4), np.float32)
    a[1, 1] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        write_exr(tmp_path / "a.exr", {"x": a})
    with pytest.raises(ValueError, match="overflows half"):
        write_exr(tmp_path / "b.exr", {"x": np.full((4, 4), 7e4, np.float32)}, half=True)
    assert not any(tmp_path.iterdir())  # nothing half-written left behind


def test_atomic_directory_commit_and_abort(tmp_path):
    final = tmp_path / "stage" / "task.abc"
    with pytest.raises(RuntimeError):
        with atomic_directory(final) as d:
            (d / "x.txt").write_text("partial")
            raise RuntimeError("boom")
    assert not final.exists() and list(final.parent.iterdir()) == []
    with atomic_directory(final) as d:
        (d / "x.txt").write_text("one")
    assert (final / "x.txt").read_text() == "one"
    # A second writer of the same (deterministic) task: the existing folder is kept.
    with atomic_directory(final) as d:
        (d / "x.txt").write_text("two")
    assert (final / "x.txt").read_text() == "one"
    assert [p.name for p in final.parent.iterdir()] == ["task.abc"]


def test_stale_tmp_removed_and_json_canonical(tmp_path):
    (tmp_path / ".tmp-task.1.2").mkdir()
    (tmp_path / ".tmp-f.json.3.4").write_text("x")
    (tmp_path / "keep").mkdir()
    assert remove_stale_tmp(tmp_path) == 2
    assert [p.name for p in tmp_path.iterdir()] == ["keep"]
    atomic_write_json(tmp_path / "a.json", {"b": 1, "a": [1, 2]})
    atomic_write_json(tmp_path / "b.json", {"a": [1, 2], "b": 1})
    assert (tmp_path / "a.json").read_bytes() == (tmp_path / "b.json").read_bytes()
    with pytest.raises(ValueError):
        atomic_write_json(tmp_path / "c.json", {"x": float("nan")})
    assert not (tmp_path / "c.json").exists()


def test_image_exr_bytes_do_not_depend_on_the_clock(tmp_path):
    """OpenImageIO stamps a capture date into EXRs by default; a rerun a second later must still
    write the same bytes (scenegen's determinism compares texture files byte for byte)."""
    import time

    from pipeline.storage.images import write_image

    pixels = np.random.default_rng(1).random((6, 5, 3)).astype(np.float32)
    write_image(tmp_path / "a.exr", pixels)
    time.sleep(1.1)
    write_image(tmp_path / "b.exr", pixels)
    a, b = (tmp_path / "a.exr").read_bytes(), (tmp_path / "b.exr").read_bytes()
    assert b"capDate" not in a
    assert a == b
