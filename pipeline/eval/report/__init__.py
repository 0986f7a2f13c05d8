"""The outputs of one evaluated scene (DESIGN.md section 8): report.json, report.md and figures.

- ``data``: the report dict (report.json): ``MethodResult``, ``ReferenceResult``,
  ``build_report``.
- ``figures``: false-colour error and guide images, the rMSE-against-time plot.
- ``markdown``: report.md, the one-page summary.
- ``write``: ``write_report``, every file of the report under one folder, report.json last.
"""

from pipeline.eval.report.data import (
    BASELINE,
    ENTRY_KEYS,
    REFERENCE,
    MethodResult,
    ReferenceResult,
    build_report,
)
from pipeline.eval.report.figures import GUIDE_PX
from pipeline.eval.report.write import write_report

__all__ = [
    "BASELINE",
    "ENTRY_KEYS",
    "GUIDE_PX",
    "REFERENCE",
    "MethodResult",
    "ReferenceResult",
    "build_report",
    "write_report",
]
