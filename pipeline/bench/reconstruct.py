"""``bench reconstruct``: does a trained R-network hold on a scene it has never seen?

The checkpoint is a train_r task folder; its run's ``manifest.resolved.yaml`` gives the dataset
settings it was trained under. The user's scene (Mitsuba 3 XML, legacy 0.6 XML or USD) goes
through the scenegen and groundtruth stages under those settings (no randomization, the film at
``--width``), into ``--out``; each crop's GT fields and sparse buffers are then reconstructed with
the checkpoint, refined as the checkpoint stores (its blend head, ``networks.blend``, or its
prior toward the samples, ``networks.shrink``; or as ``--prior-samples`` says), and scored like
the train_r test split (``train_r.evaluate``). Per samples per block: the network's and the raw
means' block rMSE (over the depths) and their ratio; ``ratio`` is the worst of those ratios
(below 1: the network beats the raw means everywhere).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from pipeline.errors import InputError

NO_RANDOMIZE = {"camera": None, "lights": None, "materials": None, "textures": None}


def _manifest(checkpoint: Path, scene: Path, width: int, crops: int,
              gt_samples_per_cell: int | None = None) -> Any:
    import yaml

    from pipeline.manifest import parse_manifest

    resolved = checkpoint.parent.parent / "manifest.resolved.yaml"
    if not resolved.is_file():
        raise InputError(f"{checkpoint}: not a train_r task folder of a run (no "
                         f"{resolved.name} two folders up)")
    doc = yaml.safe_load(resolved.read_text())
    doc["name"] = f"reconstruct-{scene.stem}"
    sg = doc["scenegen"]
    sg.update({"image_width": width, "image_height": width,
               "scenes": [{"base": str(scene.resolve()), "name": "scene", "variants": 1,
                           "randomize": NO_RANDOMIZE, "allow_missing_textures": True}]})
    doc["groundtruth"].update({"crops_per_variant": crops,
                               "splits": {"train": [], "validation": [], "test": []}})
    if gt_samples_per_cell is not None:
        doc["groundtruth"]["gt_samples_per_cell"] = gt_samples_per_cell
    doc["eval"] = {"scenes": []}
    return parse_manifest(doc, str(resolved))


def bench_reconstruct(checkpoint: str | Path, scene: str | Path, out: str | Path, *,
                      width: int = 128, crops: int = 3, device: str = "cpu",
                      prior_samples: float | str | None = "stored",
                      gt_samples_per_cell: int | None = None) -> dict[str, Any]:
    """The scores of module docstring; ``prior_samples``: ``"stored"`` (the checkpoint's
    refinement), None (the network alone), ``"blend"`` (the stored blend head) or a prior
    worth; ``gt_samples_per_cell``: a denser GT than the training's
    (None: the training's), so that the GT's own noise weighs less in both scores."""
    from pipeline.groundtruth.stage import GroundtruthStage
    from pipeline.networks import load_blend, load_weights
    from pipeline.networks.inputs import Normalization
    from pipeline.runner import SerialExecutor, StageOutputs, run_stage
    from pipeline.scenegen.stage import ScenegenStage
    from pipeline.train_r import WEIGHTS
    from pipeline.train_r.evaluate import BLEND, per_spb, score
    from pipeline.train_r.prepare import prepare

    checkpoint, scene, out = Path(checkpoint), Path(scene), Path(out)
    if not (checkpoint / WEIGHTS).is_file():
        raise InputError(f"{checkpoint}: no {WEIGHTS} (expected a train_r task folder)")
    if not scene.is_file():
        raise InputError(f"{scene}: no such scene file")
    manifest = _manifest(checkpoint, scene, width, crops, gt_samples_per_cell)
    for stage in (ScenegenStage(), GroundtruthStage()):
        rep = run_stage(stage, manifest, out, SerialExecutor(), progress=False)
        if rep.failed:
            raise InputError(f"{scene}: {stage.name} failed: {next(iter(rep.failed.values()))}")
    folders = sorted(StageOutputs.load(out, "groundtruth").tasks.values())
    files = prepare(folders, out / "prepared")
    net, meta = load_weights(checkpoint / WEIGHTS, device=device)
    norm = Normalization.from_json(meta["normalization"])
    inputs = meta.get("inputs", "paper")
    blend = load_blend(checkpoint / WEIGHTS)
    if prior_samples == "stored":
        prior = BLEND if blend is not None else meta.get("prior_samples")
    else:
        prior = prior_samples
    if prior == BLEND and blend is None:
        raise InputError(f"{checkpoint / WEIGHTS}: --prior-samples blend: the checkpoint stores "
                         "no blend head")
    nets, raw, speed = score(net, norm, files, device, inputs, (prior,), blend)
    rows = {spb: {"network_block_rmse": a, "raw_block_rmse": b,
                  "ratio": a / max(b, 1e-300)}
            for spb, (a, b) in per_spb(nets[prior], raw).items()}
    return {"checkpoint": str(checkpoint), "scene": str(scene), "kind": meta["network"]["kind"],
            "inputs": inputs, "prior_samples": prior,
            "gt_samples_per_cell": manifest.groundtruth.gt_samples_per_cell,
            "crops": len(files), "width": width, "spb": rows,
            "ratio": max(r["ratio"] for r in rows.values()),
            "inference_s_per_megapixel": speed}
