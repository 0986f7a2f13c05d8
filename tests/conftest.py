"""Shared fixtures: an activated Mitsuba variant, the repository root, the shared scenes.

The real legacy scenes live in ``../shared/scenes`` (beside the repository), which a user's
fresh clone does not have. Tests reach them only through ``shared_scenes`` (the folder) or
``shared_scene_file`` (one test per XML file in it), which skip the test where it is absent.
"""

from __future__ import annotations

from pathlib import Path

import pytest

import pipeline  # noqa: F401 - locates libLLVM before mitsuba is imported

ROOT = Path(__file__).resolve().parents[1]
SHARED_SCENES = ROOT.parent / "shared" / "scenes"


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
    """``../shared/scenes``; the test is skipped where it is not present."""
    if not SHARED_SCENES.is_dir():
        pytest.skip(f"{SHARED_SCENES} is not present (a user's fresh clone)")
    return SHARED_SCENES


def pytest_generate_tests(metafunc: pytest.Metafunc) -> None:
    """A test that takes ``shared_scene_file`` runs once per ``*/*.xml`` of the shared scenes
    (once, skipped, where they are absent)."""
    if "shared_scene_file" in metafunc.fixturenames:
        files = sorted(SHARED_SCENES.glob("*/*.xml")) if SHARED_SCENES.is_dir() else []
        metafunc.parametrize("shared_scene_file", files or [None], indirect=True,
                             ids=[f"{p.parent.name}/{p.name}" for p in files] or ["absent"])


@pytest.fixture
def shared_scene_file(request: pytest.FixtureRequest, shared_scenes: Path) -> Path:
    """One XML file of the shared scenes (``pytest_generate_tests``)."""
    return request.param


@pytest.fixture(autouse=True)
def _one_torch_thread(request):
    """One torch thread for the network and training tests: their tensors are tiny, so threads
    only add overhead, and a shared machine running other work oversubscribes them (a 2 s fit
    then takes 20 s or more)."""
    if not {"networks", "train_r"} & set(Path(str(request.node.path)).parts):
        yield
        return
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)
