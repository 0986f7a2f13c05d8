"""``bench adaptive``: Fig. 10 on any scene - Algorithm 2 with a trained Q-network against the
uniform and greedy partitions at equal sample counts, and what Algorithm 2 costs.

The checkpoint is a train_q task folder; its run gives the dataset settings
(``manifest.resolved.yaml``, as ``bench reconstruct`` reads them) and the R-network the Q-network
was trained on (``train_r/index.json``). The scene goes through scenegen and groundtruth under
those settings into ``--out``; on each crop, Algorithm 2 runs from the initial state with new
samples traced on demand, then every partition of ``adaptive.compare`` is reconstructed by the
R-network and scored against the crop's GT: the field error and the guiding second moment, per
pixel (``partitions.npz`` in ``--out``) and over the image; ``ratio`` is adaptive over the best
other partition at equal samples on each measure (below 1: adaptive wins), ``ratio_all`` over
every other partition, those that needed more samples (uniform depth 3) included. The time of
Algorithm 2 is split into tracing, the Q-network and the R-network's reconstruction of the final
hierarchies, per megapixel of valid pixels, with what it would cost on a 96 x 54 image against
5 % of a 30 s render.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

from pipeline.errors import InputError

GOAL_PIXELS = 96 * 54
GOAL_SECONDS = 0.05 * 30.0


def _r_checkpoint(q_folder: Path, r_network: str) -> Path:
    index = q_folder.parent.parent / "train_r" / "index.json"
    if not index.is_file():
        raise InputError(f"{q_folder}: no {index} (the R-network of this Q-network's run)")
    tasks = json.loads(index.read_text())["tasks"]
    if r_network not in tasks:
        raise InputError(f"{index}: no train_r task {r_network!r}")
    return index.parent / tasks[r_network]


def bench_adaptive(checkpoint: str | Path, scene: str | Path, out: str | Path, *,
                   width: int = 64, crops: int = 3, device: str = "cpu",
                   weights: str = "final") -> dict[str, Any]:
    """The scores of the module docstring; ``weights``: the checkpoint's ``final`` network or
    its ``pretrained`` one (before Algorithm 1)."""

    from pipeline.adaptive.algorithm2 import QModel
    from pipeline.adaptive.reconstruct import RModel
    from pipeline.adaptive.state import Limits
    from pipeline.bench.reconstruct import run_manifest
    from pipeline.groundtruth.stage import GroundtruthStage
    from pipeline.networks.inputs import Normalization
    from pipeline.networks.qnet import load_q
    from pipeline.render.variant import init_mitsuba
    from pipeline.runner import SerialExecutor, StageOutputs, run_stage
    from pipeline.scenegen.stage import ScenegenStage
    from pipeline.train_q import PRETRAINED, Q_WEIGHTS
    from pipeline.train_q.environment import Environment
    from pipeline.train_q.evaluate import compare_partitions, summarize
    from pipeline.train_q.examples import save as save_arrays

    checkpoint, scene, out = Path(checkpoint), Path(scene), Path(out)
    if not (checkpoint / Q_WEIGHTS).is_file():
        raise InputError(f"{checkpoint}: no {Q_WEIGHTS} (expected a train_q task folder)")
    if not scene.is_file():
        raise InputError(f"{scene}: no such scene file")
    qnet, qmeta = load_q(checkpoint / Q_WEIGHTS, device)
    if weights == "pretrained":
        if not (checkpoint / PRETRAINED).is_file():
            raise InputError(f"{checkpoint}: no {PRETRAINED}")
        qnet, _ = load_q(checkpoint / PRETRAINED, device)
    elif weights != "final":
        raise InputError(f"--weights {weights!r}: expected final or pretrained")
    rmodel = RModel.load(_r_checkpoint(checkpoint, qmeta["r_network"]), device)
    manifest = run_manifest(checkpoint, scene, width, crops)
    for stage in (ScenegenStage(), GroundtruthStage()):
        rep = run_stage(stage, manifest, out, SerialExecutor(), progress=False)
        if rep.failed:
            raise InputError(f"{scene}: {stage.name} failed: {next(iter(rep.failed.values()))}")
    folders = sorted(StageOutputs.load(out, "groundtruth").tasks.values())
    mi = init_mitsuba(manifest.render.variant)
    limits = Limits(**{"max_depth": qmeta["limits"]["max_depth"],
                       "max_spb": qmeta["limits"]["max_spb"],
                       "max_actions": qmeta["limits"]["max_actions"]})
    qmodel = QModel(qnet, Normalization.from_json(qmeta["normalization"]), device)
    per_crop, rows, arrays = [], [], {}
    t_trace = t_q = t_r = 0.0
    pixels = 0
    t0 = time.perf_counter()
    for c, folder in enumerate(folders):
        env = Environment(mi, folder, manifest.hierarchy.tile_size, rmodel, limits, 0.5,
                          manifest.render.max_depth, manifest.render.rays_per_batch,
                          seed=c + 1)
        scores, res = compare_partitions(env, qmodel, float(qmeta["stop_fraction"]),
                                         int(qmeta.get("initial_depth", 1)),
                                         manifest.eval.alpha_max)
        t_trace += res.trace_seconds
        t_q += res.q_seconds
        t_r += res.r_seconds
        pixels += int(sum(st.valid.sum() for st in res.states))
        scores.pop("_greedy_states")
        per_crop.append(scores)
        rows.append({"crop": folder.name, **{k: v.summary() for k, v in scores.items()}})
        for k, v in scores.items():
            arrays[f"{folder.name}/{k}/field_error"] = v.field_error
            arrays[f"{folder.name}/{k}/second_moment"] = v.second_moment
    save_arrays(out / "partitions.npz", arrays)
    table = summarize(per_crop)
    mp = max(pixels, 1) / 1e6
    per_mp = {"trace": t_trace / mp, "q": t_q / mp, "r": t_r / mp}
    per_mp["total"] = sum(per_mp.values())
    return {"checkpoint": str(checkpoint), "weights": weights, "scene": str(scene),
            "width": width,
            "crops": len(folders), "valid_pixels": pixels, **table, "per_crop": rows,
            "seconds_per_megapixel": per_mp,
            "seconds_at_96x54": per_mp["total"] * GOAL_PIXELS / 1e6,
            "goal_seconds_at_96x54": GOAL_SECONDS,
            "bench_seconds": time.perf_counter() - t0, "device": device}
