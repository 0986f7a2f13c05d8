"""Tasks and their identity.

A task's output folder is ``<stage>/<task id>.<hash>`` where the hash covers everything the outputs
are computed from: the stage name, the stage's code version, the task id and inputs, the manifest
parts the stage reads, the hashes of the upstream task folders it consumes, and the versions of the
numerical packages (mitsuba, drjit, torch, numpy). Change any of them and the task is recomputed
into a new folder; change none and a rerun finds it done. The same record is written into the
folder as ``task.json``, so a reader can see why a task reran.
"""

from __future__ import annotations

import ast
import hashlib
import importlib.metadata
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


PACKAGES = ("mitsuba", "drjit", "torch", "numpy")
"""The packages whose version decides the numbers a task computes."""


def package_versions() -> dict[str, str | None]:
    """The installed versions of ``PACKAGES`` (None where one is not installed)."""
    out: dict[str, str | None] = {}
    for name in PACKAGES:
        try:
            out[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            out[name] = None
    return out


def task_record(stage: str, code_version: str, task: Task, section: dict[str, Any],
                packages: dict[str, str | None]) -> dict[str, Any]:
    """Everything ``task``'s outputs are computed from: its ``task.json`` and its hash's input."""
    return {
        "stage": stage,
        "task": task.id,
        "code_version": code_version,
        "section": section,
        "inputs": task.inputs,
        # Upstream folders are themselves content-named, so their names carry their hashes.
        "upstream": {k: Path(v).name for k, v in sorted(task.upstream.items())},
        "packages": packages,
    }


def task_hash(record: dict[str, Any]) -> str:
    """The content hash naming a task's output folder, from its ``task_record``."""
    return hashlib.sha256(canonical_json(record).encode()).hexdigest()[:HASH_LEN]


class _NoStrings(ast.NodeTransformer):
    """Replaces bare string statements (docstrings, attribute docstrings) by ``pass``."""

    def visit_Expr(self, node: ast.Expr) -> ast.AST:
        if isinstance(node.value, ast.Constant) and isinstance(node.value.value, str):
            return ast.Pass()
        return node


def _code_of(source: bytes, name: str) -> str:
    """The syntax of a module without its docstrings: what its behaviour is made of."""
    try:
        tree = ast.parse(source, filename=name)
    except SyntaxError:
        return source.decode("utf-8", "replace")
    return ast.dump(_NoStrings().visit(tree), annotate_fields=False)


def source_hash(paths: list[Path]) -> str:
    """Hash of the code of source files (the default code version of a stage): comments,
    blank lines and docstrings do not count."""
    h = hashlib.sha256()
    for p in sorted(paths):
        h.update(f"{p.parent.name}/{p.name}".encode())
        h.update(b"\0")
        h.update(_code_of(p.read_bytes(), str(p)).encode())
        h.update(b"\0")
    return h.hexdigest()[:HASH_LEN]
