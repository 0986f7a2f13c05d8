"""Local frames (same basis as mitsuba.Frame3f) and tile frames."""

from __future__ import annotations

import numpy as np

from pipeline.directions.frames import (
    TilePartition,
    frame_from_normal,
    tile_frames,
    to_local,
    to_world,
)


def _unit(rng, n):
    d = rng.normal(size=(n, 3))
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def test_frame_matches_mitsuba(mi):
    rng = np.random.default_rng(0)
    n = np.concatenate([_unit(rng, 1000), [[0, 0, 1], [0, 0, -1], [1, 0, 0], [0, 0, -0.0]]])
    n = n.astype(np.float32)
    n[-1] = [0, 0, 1]
    s, t = frame_from_normal(n)
    f = mi.Frame3f(mi.Vector3f(n[:, 0], n[:, 1], n[:, 2]))
    s_mi = np.stack([np.asarray(f.s[k]) for k in range(3)], -1)
    t_mi = np.stack([np.asarray(f.t[k]) for k in range(3)], -1)
    assert np.abs(s - s_mi).max() < 1e-5
    assert np.abs(t - t_mi).max() < 1e-5


def test_frame_is_orthonormal_and_inverse():
    rng = np.random.default_rng(1)
    n = _unit(rng, 5000)
    s, t = frame_from_normal(n)
    for a, b in ((s, t), (s, n), (t, n)):
        assert np.abs((a * b).sum(-1)).max() < 1e-12
    assert np.allclose(np.linalg.norm(s, axis=1), 1) and np.allclose(np.linalg.norm(t, axis=1), 1)
    assert np.allclose(np.cross(s, t), n)  # right-handed: s x t = n
    d = _unit(rng, 5000)
    assert np.allclose(to_world(to_local(d, n), n), d)


def test_tile_partition_edges():
    part = TilePartition(height=30, width=52, tile=25)
    assert (part.rows, part.cols, part.count) == (2, 3, 6)
    idx = part.tile_of_pixels()
    assert idx[0, 0] == 0 and idx[29, 51] == 5 and idx[24, 25] == 1 and idx[25, 0] == 3
    assert part.bounds(5) == (25, 30, 50, 52)
    assert np.bincount(idx.ravel()).sum() == 30 * 52


def test_tile_frames_mean_fallbacks():
    h, w = 4, 6
    normals = np.zeros((h, w, 3))
    normals[..., 2] = 1
    valid = np.ones((h, w), bool)
    # Tile 0 (cols 0-1): tilted normals, mean along +x+z.
    normals[:2, :2] = [np.sqrt(0.5), 0, np.sqrt(0.5)]
    # Tile 1 (cols 2-3): opposite normals that cancel: falls back to its first valid pixel.
    normals[:2, 2:4] = [0, 1, 0]
    normals[:2, 3] = [0, -1, 0]
    # Tile 2 (cols 4-5): no valid pixel.
    valid[:2, 4:] = False
    part, frames, ok = tile_frames(normals, valid, tile=2)
    assert part.count == 6
    assert np.allclose(frames[0], [np.sqrt(0.5), 0, np.sqrt(0.5)], atol=1e-6)
    assert np.allclose(frames[1], [0, 1, 0])
    assert np.allclose(frames[2], [0, 0, 1]) and not ok[2]
    assert ok[[0, 1, 3, 4, 5]].all()
    assert np.allclose(np.linalg.norm(frames, axis=1), 1)
