"""Rendering glue shared by the stages: libLLVM discovery, variant choice, scenes, the tracer,
first vertices of camera paths, and the rendering a direction guide drives (``guided``)."""
