"""Tasks and their identity.

A task's output folder is ``<stage>/<task id>.<hash>`` where the hash covers everything the outputs
are computed from: the stage name, the stage's code version, the task id and inputs, the manifest
parts the stage reads, and the hashes of the upstream task folders it consumes. Change any of them
and the task is recomputed into a new folder; change none and a rerun finds it done.
"""

from __future__ import annotations

import hashlib
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pipeline.storage.atomic import canonical_json

_TASK_ID_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.+-]{0,127}$")
HASH_LEN = 16


@dataclass(frozen=True)
class Task:
    """One unit of work of a stage (e.g. one variant x one crop)."""

    id: str
    """Unique within its stage; letters, digits and ``_.+-`` (it names a folder)."""
    inputs: dict[str, Any] = field(default_factory=dict)
    """JSON-serializable parameters the task is computed from, beyond the manifest section."""
    upstream: dict[str, Path] = field(default_factory=dict)
    """Upstream task output folders this task reads, by a name the stage chooses."""

    def __post_init__(self) -> None:
        if not _TASK_ID_RE.match(self.id):
            raise ValueError(f"task id {self.id!r} is not a valid folder name")


def task_hash(
    stage: str, code_version: str, task: Task, section: dict[str, Any]
) -> str:
    """The content hash naming ``task``'s output folder."""
    doc = {
        "stage": stage,
        "code_version": code_version,
        "task": task.id,
        "inputs": task.inputs,
        "section": section,
        # Upstream folders are themselves content-named, so their names carry their hashes.
        "upstream": {k: Path(v).name for k, v in sorted(task.upstream.items())},
    }
    return hashlib.sha256(canonical_json(doc).encode()).hexdigest()[:HASH_LEN]


def source_hash(paths: list[Path]) -> str:
    """Hash of source files (the default code version of a stage)."""
    h = hashlib.sha256()
    for p in sorted(paths):
        h.update(f"{p.parent.name}/{p.name}".encode())
        h.update(b"\0")
        h.update(p.read_bytes())
        h.update(b"\0")
    return h.hexdigest()[:HASH_LEN]
