"""The data of a scene's report: what report.json holds, built from the methods' results.

``build_report`` assembles the JSON-ready report of a scene from per-(method, budget)
``MethodResult``s, the reference's ``ReferenceResult`` and the methods' ``unbiasedness_test``
results::

    {"scene": str, "reference": {"spp": int, "rmse_estimate": float, ...extra},
     "methods": {NAME: [{"time_s", "spp", "rmse", "rmse_trimmed", "budget_s", ...extra}, ...]},
     "unbiasedness": {NAME: <unbiasedness_test dict>}, "budgets": [float, ...] (sorted),
     optional "resolution": [W, H], "max_depth": int, "pixel": [x, y], ...extra}

Each method's list has one entry per budget, sorted by budget. Non-finite floats are written as
the strings "inf", "-inf", "nan" (``float()`` reads them back; the canonical JSON refuses NaN/Inf).
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pipeline.eval.metrics import json_float

BASELINE = "pt"
"""The method the equal-time table gives ratios to."""
REFERENCE = "reference"
"""File name of the reference's images (not allowed as a method name)."""

ENTRY_KEYS = ("time_s", "spp", "rmse", "rmse_trimmed", "budget_s")
_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.+-]*\Z")


def check_name(name: str) -> str:
    """``name`` if it can name a method's files and report entries, else ValueError."""
    if not isinstance(name, str) or not _NAME.match(name) or name == REFERENCE:
        raise ValueError(
            f"method name {name!r} must be letters, digits, '_', '.', '+', '-' (not starting with "
            f"a punctuation mark) and not {REFERENCE!r}"
        )
    return name


def json_ready(obj: Any, where: str) -> Any:
    """``obj`` with numpy scalars/arrays and tuples converted and non-finite floats as strings."""
    if obj is None or isinstance(obj, (bool, np.bool_, str)):
        return bool(obj) if isinstance(obj, np.bool_) else obj
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return json_float(obj)
    if isinstance(obj, Mapping):
        out = {}
        for k, v in obj.items():
            if not isinstance(k, str):
                raise TypeError(f"{where}: key {k!r} is not a string")
            out[k] = json_ready(v, f"{where}.{k}")
        return out
    if isinstance(obj, (list, tuple, np.ndarray)):
        return [json_ready(v, f"{where}[{i}]") for i, v in enumerate(obj)]
    raise TypeError(f"{where}: a {type(obj).__name__} is not JSON-serializable")


def budget_heads(report: Mapping[str, Any], budgets: Iterable[float]) -> list[str]:
    """A table column head per budget: ``N spp (T s)`` where the report's budgets are in
    path-tracer samples (``budget_spp``), else ``T s``."""
    cal = report.get("budget_spp") or {}
    spp_of = dict(zip((number(x) for x in cal.get("seconds", [])), cal.get("spp", []),
                      strict=True))
    return [f"{spp_of[number(b)]} spp ({number(b):.3g} s)" if number(b) in spp_of
            else f"{number(b):g} s" for b in budgets]


def number(v: Any) -> float:
    """A report number back as a float ("inf" strings included; anything else is NaN)."""
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan


@dataclass
class MethodResult:
    """One method at one time budget."""

    name: str
    budget_s: float  # requested
    time_s: float  # measured: everything the method spent
    spp: int
    rmse: float
    rmse_trimmed: float
    extra: dict[str, Any] = field(default_factory=dict)  # e.g. training passes, alpha statistics

    def to_json(self) -> dict[str, Any]:
        """The report entry (the name is the key it is listed under)."""
        clash = sorted(set(self.extra) & set(ENTRY_KEYS))
        if clash:
            raise ValueError(f"method {self.name!r}: extra keys {clash} clash with the entry's own")
        entry: dict[str, Any] = {
            "time_s": json_float(self.time_s),
            "spp": int(self.spp),
            "rmse": json_float(self.rmse),
            "rmse_trimmed": json_float(self.rmse_trimmed),
            "budget_s": json_float(self.budget_s),
        }
        entry.update(json_ready(self.extra, f"method {self.name!r} extra"))
        return entry

    @classmethod
    def from_json(cls, name: str, entry: Mapping[str, Any]) -> MethodResult:
        """Inverse of ``to_json`` (non-finite values come back as floats, extras as written)."""
        extra = {k: v for k, v in entry.items() if k not in ENTRY_KEYS}
        return cls(name, number(entry["budget_s"]), number(entry["time_s"]), int(entry["spp"]),
                   number(entry["rmse"]), number(entry["rmse_trimmed"]), extra)


@dataclass
class ReferenceResult:
    """The reference of a scene: high-spp path tracing, with its own estimated rMSE."""

    spp: int
    rmse_estimate: float
    extra: dict[str, Any] = field(default_factory=dict)  # e.g. rounds, time_s, cache key

    def to_json(self) -> dict[str, Any]:
        clash = sorted(set(self.extra) & {"spp", "rmse_estimate"})
        if clash:
            raise ValueError(f"reference: extra keys {clash} clash with its own")
        out: dict[str, Any] = {"spp": int(self.spp),
                               "rmse_estimate": json_float(self.rmse_estimate)}
        out.update(json_ready(self.extra, "reference extra"))
        return out


def build_report(scene: str, reference: ReferenceResult, results: Iterable[MethodResult],
                 unbiasedness: Mapping[str, Mapping[str, Any]] | None = None, *,
                 resolution: tuple[int, int] | None = None, max_depth: int | None = None,
                 pixel: tuple[int, int] | None = None,
                 extra: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Assemble the JSON-ready report of one scene (format in the module docstring).

    ``resolution`` is (width, height), ``pixel`` (x, y) = (column, row) of the guide squares.
    Methods are listed in the order they first appear in ``results``, each method's entries by
    budget; two results for the same method and budget are an error.
    """
    methods: dict[str, list[MethodResult]] = {}
    for r in results:
        methods.setdefault(check_name(r.name), []).append(r)
    budgets: set[float] = set()
    for name, rs in methods.items():
        rs.sort(key=lambda r: r.budget_s)
        seen = [r.budget_s for r in rs]
        if len(set(seen)) != len(seen):
            raise ValueError(f"method {name!r} has more than one result for a budget: {seen}")
        budgets.update(seen)
    report: dict[str, Any] = {
        "scene": str(scene),
        "reference": reference.to_json(),
        "methods": {name: [r.to_json() for r in rs] for name, rs in methods.items()},
        "unbiasedness": json_ready(dict(unbiasedness or {}), "unbiasedness"),
        "budgets": [json_float(b) for b in sorted(budgets)],
    }
    if resolution is not None:
        report["resolution"] = [int(resolution[0]), int(resolution[1])]
    if max_depth is not None:
        report["max_depth"] = int(max_depth)
    if pixel is not None:
        report["pixel"] = [int(pixel[0]), int(pixel[1])]
    for key, value in (extra or {}).items():
        if key in report:
            raise ValueError(f"report extra key {key!r} clashes with a report key")
        report[key] = json_ready(value, f"report extra {key}")
    return report
