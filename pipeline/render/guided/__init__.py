"""Rendering that a direction guide drives: the ``guided`` Mitsuba integrator and its guides.

- ``guide``: the ``DirectionGuide`` protocol, what the integrator asks of any guide.
- ``integrator``: the ``guided`` integrator (one-sample MIS of the BSDF and a guide).
- ``pixel``: ``PixelGuide``, per-pixel leaf distributions over each pixel's square.
- ``sdtree``: Mueller et al.'s SD-tree as a guide (tree, device tables, recording).

Everything here is rendering: the evaluation (``pipeline.eval``) and any learned method use it
without it knowing about them.
"""
