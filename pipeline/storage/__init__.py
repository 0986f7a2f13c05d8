"""Storage shared by the stages: atomic file and folder writes, EXR feature maps."""

from pipeline.storage.atomic import (
    atomic_directory,
    atomic_write_bytes,
    atomic_write_json,
    atomic_write_text,
)
from pipeline.storage.exr import read_exr, write_exr

__all__ = [
    "atomic_directory",
    "atomic_write_bytes",
    "atomic_write_json",
    "atomic_write_text",
    "read_exr",
    "write_exr",
]
