"""The registry of the evaluation's methods by name (``pipeline.manifest.method_names``): the
only module that imports every kind of method (``methods``, ``sdtree``, ``learned``,
``applications``; all build on ``context``)."""

from __future__ import annotations

from pipeline.eval.applications import FieldApplication, MonteCarlo, Oidn
from pipeline.eval.context import Method
from pipeline.eval.learned import LearnedOracle, Ours
from pipeline.eval.methods import Oracle, PathTracer, Samples
from pipeline.eval.sdtree.method import SDTreeMethod
from pipeline.manifest.method_names import LEARNED_KINDS, parse_method_name


def make_method(name: str) -> Method:
    """A method by its report name (``pipeline.manifest.method_names``; ValueError if none)."""
    parsed = parse_method_name(name)
    if parsed.application != "render":
        if parsed.kind in ("ours", "oracle"):
            return FieldApplication(parsed.application, parsed.kind == "oracle",
                                    indirect="indirect" in parsed.tokens)
        if parsed.kind == "oidn":
            return Oidn(parsed.application)
        return MonteCarlo(parsed.application)
    if parsed.kind == "learned-oracle":
        return LearnedOracle()
    if parsed.kind in LEARNED_KINDS:
        return Ours(parsed.kind == "ours-r-only")
    if parsed.kind == "pt":
        return PathTracer()
    if parsed.kind == "samples":
        return Samples(list(parsed.tokens))
    if parsed.kind == "oracle":
        return Oracle(parsed.depth, list(parsed.tokens))
    return SDTreeMethod()
