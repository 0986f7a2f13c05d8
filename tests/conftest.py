"""Shared fixtures: an activated Mitsuba variant, the repository root, the shared scenes."""

from __future__ import annotations

from pathlib import Path

import pytest

import pipeline  # noqa: F401 - locates libLLVM before mitsuba is imported

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared"


@pytest.fixture(scope="session")
def mi():
    """Mitsuba with llvm_ad_rgb active (all tests share one variant)."""
    from pipeline.render.variant import init_mitsuba

    return init_mitsuba("llvm_ad_rgb")


@pytest.fixture(scope="session")
def repo_root() -> Path:
    return ROOT


@pytest.fixture(scope="session")
def shared_scenes() -> Path:
    path = SHARED / "scenes"
    if not path.is_dir():
        pytest.skip("../shared/scenes is not present (a user's fresh clone)")
    return path
