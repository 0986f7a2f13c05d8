"""A film cut into tiles: every valid pixel once, its vertex and frame, finite G maps."""

from __future__ import annotations

import numpy as np
import pytest


@pytest.fixture(scope="module")
def film(mi):
    from pipeline.adaptive.film import film_tiles
    from tests.render.cornell import cornell

    scene = cornell(mi, "cornell", 30)
    return scene, film_tiles(mi, scene, 25, 4, seed=3)


def test_every_valid_pixel_is_in_one_tile(mi, film):
    from pipeline.render.firsthit import first_hits

    scene, ft = film
    ti = ft.inputs
    assert ti.tiles == 4 and ti.pixels == 625  # 30 x 30 in tiles of 25: 2 x 2, padded
    ys, xs = np.mgrid[0:30, 0:30]
    hits = first_hits(mi, scene, np.stack([xs.ravel() + 0.5, ys.ravel() + 0.5], -1), seed=3)
    idx = ft.film_index[ti.valid]
    assert len(np.unique(idx)) == len(idx)  # no pixel twice
    assert set(idx.tolist()) == set(np.flatnonzero(hits.valid).tolist())
    back = ft.to_film(ti.points)
    assert np.allclose(back[hits.valid], hits.position[hits.valid], atol=1e-4)


def test_frames_and_inputs_are_consistent(film):
    _, ft = film
    ti = ft.inputs
    assert np.allclose(np.linalg.norm(ti.frames, axis=1), 1.0, atol=1e-5)
    assert np.all(np.isfinite(ti.g)) and ti.g.shape == (4, 32, 25, 25)
    assert np.all(ti.g[:, 24:26] == 0)  # the radiance gradients come from the samples
    v = ti.valid.reshape(4, 25, 25)
    assert np.all(ti.g[:, :, ~v.any(0)] == 0)  # padding is empty
    # Each pixel's local normal is its world normal in its tile's frame: same angle to it.
    cos_world = np.einsum("tpc,tc->tp", ti.normals, ti.frames)
    cos_local = ti.local_normals.reshape(4, 3, -1)[:, 2]
    assert np.allclose(cos_world[ti.valid], cos_local[ti.valid], atol=1e-4)
    assert ti.crop_index[ti.valid].min() == 0
