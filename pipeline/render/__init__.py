"""Rendering glue shared by the stages: libLLVM discovery, variant choice, scenes, the tracer."""
