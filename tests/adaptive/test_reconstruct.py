"""The R-network on tile states: only the parents of leaves are reconstructed, and what they
give is what reconstructing every internal node gives."""

from __future__ import annotations

import numpy as np

from pipeline.adaptive import Limits, SampleSource, crop_tiles
from pipeline.adaptive.reconstruct import leaf_values, reconstruct_nodes
from pipeline.adaptive.state import REFINE, initial_states, perform
from pipeline.adaptive.tiles import crop_scene
from pipeline.directions import blocks as B


def test_leaves_come_from_their_parents_alone(mi, tiny_groundtruth, untrained_rmodel):
    from pipeline.render.tracer import IncidentRadianceTracer

    m, _, crops = tiny_groundtruth
    tiles = crop_tiles(crops[1], m.hierarchy.tile_size)
    tracer = IncidentRadianceTracer(mi.load_file(str(crop_scene(crops[1]))), 3, 1 << 18)
    src = SampleSource(tracer, tiles, 11)
    st = initial_states(src, Limits(3, 4, 8), 1, 1, [0])[0]
    k1 = int(B.block_key(1, 1, 2))
    perform([(st, k1, REFINE)], src)
    k2 = int(B.block_key(2, 5, 9))
    perform([(st, k2, REFINE)], src)
    # Internal: the root, k1, k2. Every node has a leaf child, so the parents are all three;
    # refine all of k1's other children and k1 has none left.
    kids = B.block_key(*B.children(*B.unpack_key(k1))).tolist()
    perform([(st, int(k), REFINE) for k in kids if k != k2], src)
    internal = [int(B.block_key(d, u, v)) for d, u, v in zip(*st.hierarchy.internal,
                                                             strict=True)]
    assert k1 in internal
    calls = []
    real = untrained_rmodel.rec.forward

    def counting(g, *a, **kw):
        calls.append(g.shape[0])
        return real(g, *a, **kw)

    untrained_rmodel.rec.forward = counting
    try:
        got = leaf_values(untrained_rmodel, tiles, [st])[0]
    finally:
        untrained_rmodel.rec.forward = real
    assert sum(calls) == len(internal) - 1  # k1 holds no leaf: not reconstructed
    full = dict(zip(internal, reconstruct_nodes(untrained_rmodel, tiles,
                                                [(st, k) for k in internal]), strict=True))
    for j, key in enumerate(st.leaf_keys().tolist()):
        d, u, v = (int(x) for x in B.unpack_key(key))
        pk = int(B.block_key(*B.parent(d, u, v)))
        slot = 4 * (u % 4) + (v % 4)
        np.testing.assert_allclose(got[:, j], full[pk][:, slot], rtol=1e-5, atol=1e-8)
