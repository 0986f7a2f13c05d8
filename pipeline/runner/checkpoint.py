"""Checkpoints of a long task: its state at a step, kept in the task's work folder.

A task that trains for many steps saves its state every few steps with ``save_checkpoint`` and,
when it starts, asks ``load_checkpoint`` for the last one: a rerun after a kill resumes there
instead of at step 0. One file per task, replaced atomically, so a kill during a save leaves the
previous checkpoint whole. The state is bytes (``torch.save`` or ``np.savez`` into a buffer): the
task decides what its state is, and it must hold everything the next steps depend on (weights,
optimizer moments, the step), so that a resumed run ends byte-identical to an uninterrupted one.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from pipeline.storage.atomic import atomic_write_bytes

CHECKPOINT = "checkpoint.npz"


def save_checkpoint(work_dir: Path, step: int, state: bytes) -> None:
    """Keep ``state`` as the task's state after ``step`` steps (replacing the previous one)."""
    buf = io.BytesIO()
    np.savez(buf, step=np.int64(step), state=np.frombuffer(state, dtype=np.uint8))
    atomic_write_bytes(Path(work_dir) / CHECKPOINT, buf.getvalue())


def load_checkpoint(work_dir: Path | None) -> tuple[int, bytes] | None:
    """The last saved (step, state) of the task, or None when it starts from scratch."""
    if work_dir is None:
        return None
    path = Path(work_dir) / CHECKPOINT
    if not path.is_file():
        return None
    with np.load(path) as f:
        return int(f["step"]), f["state"].tobytes()
