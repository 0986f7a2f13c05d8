"""Directions and blocks (DESIGN.md sections 2-3, paper section 3).

- ``square``: the cosine-weighted unit square <-> local direction map.
- ``frames``: local frames from normals, the tile partition and tile frames.
- ``blocks``: block ids (depth, iu, iv), areas, parents, 4 x 4 children.
- ``hierarchy``: a tile's block hierarchy and its leaves.
- ``guiding``: the piecewise-constant guiding distribution over leaves (numpy);
  ``guiding_dr``: the same distribution in Dr.Jit, for use inside a Mitsuba integrator.
"""
