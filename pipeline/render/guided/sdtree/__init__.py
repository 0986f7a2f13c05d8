"""Mueller et al.'s SD-tree (Practical Path Guiding, EGSR 2017) as a guide of the ``guided``
integrator.

- ``tree``: the numpy tree (spatial binary tree of directional quadtrees): building, recording,
  refinement and the per-leaf selection probability.
- ``voxels``: a voxel grid that starts the spatial descent deep in the tree.
- ``guide_dr``: the tree's Dr.Jit tables: lookup, sampling and pdf inside symbolic loops.
- ``record_dr``: a pass's vertex records binned per leaf on the device.
- ``direction_guide``: the ``DirectionGuide`` the integrator samples.

The Dr.Jit modules need a Mitsuba variant set before their objects are created.
"""
