"""Shared fixtures: an activated Mitsuba variant, the repository root, the shared scenes.

The real legacy scenes live in ``../shared/scenes`` (beside the repository), which a user's
fresh clone does not have. Tests reach them only through ``shared_scenes`` (the folder) or
``shared_scene_file`` (one test per XML file in it), which skip the test where it is absent.
"""

from __future__ import annotations

import subprocess
import sys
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


@pytest.fixture(scope="session")
def smoke_run(tmp_path_factory) -> tuple[Path, subprocess.CompletedProcess]:
    """``python -m pipeline run`` on manifests/smoke.yaml, once a session: (run folder, the
    finished process). Shared by the end-to-end test of the command line and the viewer's."""
    out = tmp_path_factory.mktemp("smoke") / "o"
    r = subprocess.run([sys.executable, "-m", "pipeline", "run", "--manifest",
                        "manifests/smoke.yaml", "--out", str(out)], capture_output=True,
                       text=True, cwd=ROOT, timeout=900)
    return out, r


@pytest.fixture(scope="session")
def tiny_groundtruth(mi, tmp_path_factory):
    """A real groundtruth run on a small room (2 variants, one 12 x 12 crop each, 6 x 6 tiles,
    GT at depth 2): (manifest, run folder, crop folders in task order)."""
    from pipeline.groundtruth.stage import GroundtruthStage
    from pipeline.manifest import parse_manifest
    from pipeline.runner import SerialExecutor, StageOutputs, run_stage
    from pipeline.scenegen.stage import ScenegenStage
    from tests.scenes.factory import small_room

    d = tmp_path_factory.mktemp("tiny-gt")
    scene = small_room(d / "room", size=24)
    m = parse_manifest({
        "name": "tiny", "seed": 5, "render": {"max_depth": 4},
        "hierarchy": {"tile_size": 6, "max_depth": 2, "max_samples_per_block": 4,
                      "max_actions": 6},
        "scenegen": {"image_width": 24, "image_height": 24, "preview_spp": 4,
                     "scenes": [{"base": str(scene), "name": "room", "variants": 2}]},
        "groundtruth": {"crop_size": 12, "crops_per_variant": 1, "feature_spp": 2,
                        "gt_resolution": 16, "gt_samples_per_cell": 4,
                        "samples_per_block": [1, 2], "block_depths": [1, 2],
                        "parents_per_tile": 2}})
    out = d / "run"
    for stage in (ScenegenStage(), GroundtruthStage()):
        rep = run_stage(stage, m, out, SerialExecutor(), progress=False)
        assert not rep.failed, rep.failed
    crops = [v for _, v in sorted(StageOutputs.load(out, "groundtruth").tasks.items())]
    return m, out, crops


@pytest.fixture(scope="session")
def untrained_rmodel():
    """A real (untrained, seeded) image-direction R-network as the adaptive sampler loads one,
    with the conserving output the manifests train."""
    import numpy as np
    import torch

    from pipeline.adaptive.reconstruct import RModel
    from pipeline.networks import Normalization, RadianceReconstructor, make_r_network
    from pipeline.networks.inputs import INPUTS
    from tests.networks.helpers import TINY

    torch.manual_seed(0)
    g, r = INPUTS["paper"]
    cfg = TINY.model_copy(update={"output": "conserving", "integral_kernel": 3,
                                  "integral_layers": 1, "integral_kernels": 4})
    net = make_r_network(cfg, "image-direction", g, r).eval()
    norm = Normalization(np.zeros(g, np.float32), np.ones(g, np.float32))
    return RModel(RadianceReconstructor(net, norm, "paper"), None, {"inputs": "paper"})
