"""What the gates measured on a scene, kept between evaluations (DESIGN.md section 8).

The guided integrator's cost per sample over ``path``'s (per guide frame) and the time of the
scene's last gate probe are properties of the scene, its film and the integrators, not of one
run: ``methods.gate`` keeps them in ``EvalContext.shared`` under ``gate:`` keys for the later
runs of an evaluation, and this module keeps them beside the cached references, under the
scene's key, for the later evaluations of the scene. A gate that starts from them decides a
guide whose gain they already beat without building, compiling or probing it, which is what a
"no" costs at a small budget: a probe of seconds. They were measured on the machine of the
evaluation that wrote them, with whatever load it had; every gate that probes measures again.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from pipeline.storage.atomic import atomic_write_json

PREFIX = "gate:"


def _path(cache: Path, key: str) -> Path:
    return Path(cache) / f"{key}.gate.json"


def load_costs(cache: Path | None, key: str) -> dict[str, float]:
    """The ``gate:`` values cached for scene ``key`` ({} without a cache, an entry, or with one
    that cannot be read: it is measured again)."""
    if cache is None or not _path(cache, key).is_file():
        return {}
    try:
        doc = json.loads(_path(cache, key).read_text())
        return {str(k): float(v) for k, v in doc.items() if str(k).startswith(PREFIX)}
    except (OSError, ValueError, TypeError, AttributeError):
        return {}


def save_costs(cache: Path | None, key: str, shared: dict[str, Any]) -> None:
    """Keep the ``gate:`` numbers of ``shared`` for scene ``key`` (merged over what is cached)."""
    if cache is None:
        return
    values = {k: float(v) for k, v in shared.items()
              if k.startswith(PREFIX) and isinstance(v, int | float)}
    if values:
        Path(cache).mkdir(parents=True, exist_ok=True)
        atomic_write_json(_path(cache, key), {**load_costs(cache, key), **values})
