"""``bench reconstruct``: Fig. 6-7 of a trained R-network on a scene it has never seen.

The checkpoint is a train_r task folder (its run's ``manifest.resolved.yaml`` gives the dataset
settings it was trained under) or a shipped checkpoint folder such as ``pipeline/models/cpu``
(its ``r/`` network, with the ``manifest.resolved.yaml`` shipped beside it, or the repository's
``manifests/cpu.yaml`` for a folder shipped before that file was). The user's scene (Mitsuba 3
XML, legacy 0.6 XML or USD) goes through the scenegen and groundtruth stages under those
settings, with no randomization, the film at ``--width``, samples per block 1, 4 and 16 (16, 64
and 256 samples a pixel on the root's 4 x 4 blocks), the depths the network was trained on, and
a second GT of an independent seed for every crop, into ``--out``. Each crop is reconstructed
with the checkpoint, refined as it stores, and scored like the train_r test split
(``train_r.evaluate``): per (spb, depth) the network, the raw means, the all-black field and the
second GT (the noise floor) by the noise-corrected block error, the network's energy ratio; the
image error of the integrated field per samples a pixel. ``ratio`` is the worst network/raw
block-error ratio over spb 1-4 and depths 1-2, ``black_ratio`` the same against black,
``image_ratio`` the network/raw image error at 64 samples a pixel.

With ``untrained``, the checkpoint's network is rebuilt freshly initialized from its stored
configuration (torch seeded by the run's manifest seed) under its normalization: the start its
training began from, which for the conserving output is the geometry filter alone.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from pipeline.errors import InputError

NO_RANDOMIZE = {"camera": None, "lights": None, "materials": None, "textures": None}
SPB = [1, 4, 16]
RESOLVED = "manifest.resolved.yaml"
SHIPPED_MANIFEST = Path(__file__).resolve().parents[2] / "manifests" / "cpu.yaml"
"""The settings of a shipped checkpoint that has no resolved manifest beside it."""


def _weights_and_manifest(checkpoint: Path) -> tuple[Path, Path]:
    """The network's folder and the manifest it was trained under, for a train_r task folder
    or a shipped checkpoint folder."""
    from pipeline.train_r import WEIGHTS

    if (checkpoint / WEIGHTS).is_file():  # a train_r task folder of a run
        resolved = checkpoint.parent.parent / RESOLVED
        if not resolved.is_file():
            raise InputError(f"{checkpoint}: not a train_r task folder of a run (no "
                             f"{RESOLVED} two folders up)")
        return checkpoint, resolved
    if (checkpoint / "r" / WEIGHTS).is_file():  # a shipped checkpoint
        resolved = checkpoint / RESOLVED
        if not resolved.is_file():
            resolved = SHIPPED_MANIFEST
        if not resolved.is_file():
            raise InputError(f"{checkpoint}: a shipped checkpoint without {RESOLVED}, and "
                             f"{SHIPPED_MANIFEST} is not there to stand in")
        return checkpoint / "r", resolved
    raise InputError(f"{checkpoint}: no {WEIGHTS} nor r/{WEIGHTS} (expected a train_r task "
                     "folder or a shipped checkpoint folder)")


def scene_manifest(resolved: Path, scene: Path, width: int, crops: int,
                   groundtruth: dict[str, Any] | None = None) -> Any:
    """The manifest of ``resolved`` (a run's resolved manifest) for one scene file: its
    dataset settings, the scene alone with no randomization, a square film of ``width``,
    ``crops`` crops, no splits, and ``groundtruth``'s settings over the run's."""
    import yaml

    from pipeline.manifest import parse_manifest

    doc = yaml.safe_load(resolved.read_text())
    doc["name"] = f"reconstruct-{scene.stem}"
    sg = doc["scenegen"]
    sg.update({"image_width": width, "image_height": width,
               "scenes": [{"base": str(scene.resolve()), "name": "scene", "variants": 1,
                           "randomize": NO_RANDOMIZE, "allow_missing_textures": True}]})
    doc["groundtruth"].update({"crops_per_variant": crops,
                               "splits": {"train": [], "validation": [], "test": []},
                               **(groundtruth or {})})
    doc["eval"] = {"scenes": []}
    return parse_manifest(doc, str(resolved))


def run_manifest(checkpoint: Path, scene: Path, width: int, crops: int) -> Any:
    """``scene_manifest`` under the settings of the run that a task folder ``checkpoint``
    belongs to (``bench adaptive``)."""
    resolved = checkpoint.parent.parent / RESOLVED
    if not resolved.is_file():
        raise InputError(f"{checkpoint}: not a task folder of a run (no {RESOLVED} two "
                         "folders up)")
    return scene_manifest(resolved, scene, width, crops)


def _manifest(resolved: Path, scene: Path, width: int, crops: int, depths: list[int],
              gt_samples_per_cell: int | None = None) -> Any:
    gt: dict[str, Any] = {"samples_per_block": SPB,
                          "block_depths": list(range(1, max(depths) + 1)),
                          "second_gt": ["train", "validation", "test"]}
    if gt_samples_per_cell is not None:
        gt["gt_samples_per_cell"] = gt_samples_per_cell
    return scene_manifest(resolved, scene, width, crops, gt)


def bench_reconstruct(checkpoint: str | Path, scene: str | Path, out: str | Path, *,
                      width: int = 128, crops: int = 3, device: str = "cpu",
                      prior_samples: float | str | None = "stored",
                      gt_samples_per_cell: int | None = None,
                      untrained: bool = False) -> dict[str, Any]:
    """The scores of the module docstring; ``prior_samples``: ``"stored"`` (the checkpoint's
    refinement; with ``untrained``, none), None (the network alone), ``"blend"`` (the stored
    blend head) or a prior worth; ``gt_samples_per_cell``: a denser GT than the training's
    (None: the training's); ``untrained``: the checkpoint's configuration freshly
    initialized (module docstring)."""
    import torch
    import yaml

    from pipeline.groundtruth.stage import GroundtruthStage
    from pipeline.manifest import parse_manifest
    from pipeline.networks import load_blend, load_weights
    from pipeline.networks.inputs import Normalization
    from pipeline.networks.io import NETWORK_KEY, network_from_meta
    from pipeline.runner import SerialExecutor, StageOutputs, run_stage
    from pipeline.scenegen.stage import ScenegenStage
    from pipeline.train_r import WEIGHTS
    from pipeline.train_r.evaluate import BLEND, column, image_ratio, score, worst_ratio
    from pipeline.train_r.prepare import prepare

    checkpoint, scene, out = Path(checkpoint), Path(scene), Path(out)
    folder, resolved = _weights_and_manifest(checkpoint)
    if not scene.is_file():
        raise InputError(f"{scene}: no such scene file")
    net, meta = load_weights(folder / WEIGHTS, device=device)
    trained = parse_manifest(yaml.safe_load(resolved.read_text()), str(resolved))
    if untrained:
        torch.manual_seed(trained.seed % 2**63)
        net = network_from_meta(meta[NETWORK_KEY]).to(device).eval()
    depths = [int(d) for d in meta.get("depths") or trained.groundtruth.dense_depths()]
    if not depths:
        raise InputError(f"{folder / WEIGHTS}: the checkpoint names no trained block depth")
    manifest = _manifest(resolved, scene, width, crops, depths, gt_samples_per_cell)
    for stage in (ScenegenStage(), GroundtruthStage()):
        rep = run_stage(stage, manifest, out, SerialExecutor(), progress=False)
        if rep.failed:
            raise InputError(f"{scene}: {stage.name} failed: {next(iter(rep.failed.values()))}")
    folders = sorted(StageOutputs.load(out, "groundtruth").tasks.values())
    files = prepare(folders, out / "prepared")
    norm = Normalization.from_json(meta["normalization"])
    inputs = meta.get("inputs", "paper")
    blend = None if untrained else load_blend(folder / WEIGHTS)
    if prior_samples == "stored" and untrained:
        prior = None
    elif prior_samples == "stored":
        prior = BLEND if blend is not None else meta.get("prior_samples")
    else:
        prior = prior_samples
    if prior == BLEND and blend is None:
        raise InputError(f"{folder / WEIGHTS}: --prior-samples blend: the checkpoint stores "
                         "no blend head" + (" (--untrained has none)" if untrained else ""))
    sc, speed = score(net, norm, files, device, inputs, (prior,), blend, set(depths))
    name = column(prior)
    return {"checkpoint": str(checkpoint), "scene": str(scene), "kind": meta["network"]["kind"],
            "inputs": inputs, "prior_samples": prior, "depths": depths, "untrained": untrained,
            "gt_samples_per_cell": manifest.groundtruth.gt_samples_per_cell,
            "crops": len(files), "width": width,
            "rows": sc.rows(name), "image": sc.image_rows(name),
            "ratio": worst_ratio(sc, name, "raw", max_spb=4, max_depth=2),
            "black_ratio": worst_ratio(sc, name, "black", max_spb=4, max_depth=2),
            "image_ratio": image_ratio(sc, name, 4),
            "inference_s_per_megapixel": speed}
