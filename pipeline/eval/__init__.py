"""The evaluation protocol (DESIGN.md sections 7-9): methods rendered to time budgets, the
reference, metrics, comparisons and the report. The rendering a guide drives (the ``guided``
integrator and its guides) is ``pipeline.render.guided``."""
