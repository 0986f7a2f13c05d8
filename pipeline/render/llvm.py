"""Locate a libLLVM that Dr.Jit's LLVM backend can use (DESIGN.md section 10).

Mitsuba's ``llvm_*`` variants abort in instruction selection with LLVM 15; 16 or newer works.
The search is a few globs (no subprocess), cheap enough to run on every import of the package.
"""

from __future__ import annotations

import glob
import os
import re

MIN_VERSION = 16

_SEARCH_DIRS = (
    "/usr/lib/x86_64-linux-gnu",
    "/usr/lib/aarch64-linux-gnu",
    "/usr/lib64",
    "/usr/lib",
    "/usr/local/lib",
    "/usr/lib/llvm-*/lib",
    "/opt/homebrew/opt/llvm/lib",
    "/usr/local/opt/llvm/lib",
)

INSTALL_HINT = (
    "Mitsuba's llvm_* variants need libLLVM 16 or newer and none was found: "
    "on Debian/Ubuntu run 'apt-get install libllvm19' (or 'make setup' as root), "
    "or set DRJIT_LIBLLVM_PATH to a libLLVM.so of version >= 16"
)

_VERSION_RE = re.compile(r"libLLVM(?:-|\.so\.)(\d+)")


def _version(path: str) -> int | None:
    m = _VERSION_RE.search(os.path.basename(path))
    return int(m.group(1)) if m else None


def find_libllvm() -> str | None:
    """Return the newest libLLVM >= 16 found in the usual places, or None."""
    best: tuple[int, str] | None = None
    for pattern in _SEARCH_DIRS:
        for d in glob.glob(pattern):
            for f in glob.glob(os.path.join(d, "libLLVM*")):
                v = _version(f)
                if v is not None and v >= MIN_VERSION and (best is None or v > best[0]):
                    best = (v, f)
            dylib = os.path.join(d, "libLLVM.dylib")
            if best is None and os.path.exists(dylib):
                best = (MIN_VERSION, dylib)
    return best[1] if best else None


def configure_libllvm() -> str | None:
    """Set DRJIT_LIBLLVM_PATH unless the user already did; return the path in use (or None)."""
    current = os.environ.get("DRJIT_LIBLLVM_PATH")
    if current:
        return current
    found = find_libllvm()
    if found:
        os.environ["DRJIT_LIBLLVM_PATH"] = found
    return found
