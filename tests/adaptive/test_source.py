"""New samples on demand: lanes traced a batch at a time and reduced into per-pixel sums; the
counts are exact whatever the batching, and each batch draws its own random numbers."""

from __future__ import annotations

import numpy as np

from pipeline.adaptive import SampleSource, crop_tiles
from pipeline.adaptive.source import Request
from pipeline.adaptive.tiles import crop_scene


def _source(mi, tiny_groundtruth, rays_per_batch, seed=3):
    from pipeline.render.tracer import IncidentRadianceTracer

    m, _, crops = tiny_groundtruth
    tiles = crop_tiles(crops[1], m.hierarchy.tile_size)
    scene = mi.load_file(str(crop_scene(crops[1])))
    return SampleSource(IncidentRadianceTracer(scene, 3, rays_per_batch), tiles, seed)


def test_batches_reduce_to_exact_counts_and_draw_their_own_numbers(mi, tiny_groundtruth):
    big = _source(mi, tiny_groundtruth, 1 << 20)
    small = _source(mi, tiny_groundtruth, 97)  # a prime: batches cut through requests
    t = 0
    pixels = big.tiles.valid[t].copy()
    pixels[::3] = False
    reqs = [Request(t, 1, 1, 2, pixels, 8), Request(t, 2, 5, 9, big.tiles.valid[t], 3),
            Request(t, 1, 0, 0, pixels, 1)]
    one, many = big.trace(reqs), small.trace(reqs)
    valid = big.tiles.valid[t]
    for r, a, b in zip(reqs, one, many, strict=True):
        want = np.where(r.pixels & valid, r.n, 0)
        assert np.array_equal(a.drawn, want) and np.array_equal(b.drawn, want)
        assert np.all(a.traced <= a.drawn) and np.all(b.traced <= b.drawn)
        assert np.all(a.sum[~(r.pixels & valid)] == 0) and np.all(b.sum >= 0)
        assert np.all(a.sq >= 0) and np.all(np.isfinite(b.sq))
    assert big.rays == int(sum(a.traced.sum() for a in one))
    # The batched call is not the unbatched one repeated: its batches have their own seeds.
    assert not np.allclose(np.concatenate([a.sum for a in one]),
                           np.concatenate([b.sum for b in many]))
    # Same source, same requests: the same sums.
    again = _source(mi, tiny_groundtruth, 97).trace(reqs)
    for b, c in zip(many, again, strict=True):
        assert np.array_equal(b.sum, c.sum) and np.array_equal(b.traced, c.traced)
