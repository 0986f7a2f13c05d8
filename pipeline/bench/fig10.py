"""``bench fig10``: train_q's Fig. 10 on a finished run's test split, rerun with today's code.

The Q-network, the R-network, the crops and the seeds are the run's (its train_q task folder,
``task.json``, ``manifest.resolved.yaml``); what can change is how Algorithm 2 runs:
``actions_per_step`` (k actions on distinct leaves per tile per step) and ``block_stop`` (the
paper's per-block 0.02 % of the pixel's irradiance). ``--salt`` draws the samples with other
seeds: the spread of two salts is the noise a change of the algorithm is measured against. The
result puts the stored figures (``metrics.json``) beside the rerun.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from pipeline.errors import InputError


def bench_fig10(run: str | Path, *, actions_per_step: int = 1, block_stop: float = 0.0,
                salt: str = "", task: str = "q") -> dict[str, Any]:
    import yaml

    from pipeline.adaptive.algorithm2 import QModel
    from pipeline.adaptive.reconstruct import RModel
    from pipeline.adaptive.state import Limits
    from pipeline.manifest import parse_manifest
    from pipeline.networks.inputs import Normalization
    from pipeline.networks.qnet import load_q
    from pipeline.render.variant import init_mitsuba
    from pipeline.seeds import uint32_seed
    from pipeline.train_q import Q_WEIGHTS
    from pipeline.train_q.environment import Environment
    from pipeline.train_q.evaluate import compare_partitions, summarize

    run = Path(run)
    resolved = run / "manifest.resolved.yaml"
    index = run / "train_q" / "index.json"
    for need in (resolved, index):
        if not need.is_file():
            raise InputError(f"{run}: no {need.relative_to(run)} (a finished pipeline run)")
    tasks = json.loads(index.read_text())["tasks"]
    if task not in tasks:
        raise InputError(f"{index}: no train_q task {task!r}")
    folder = index.parent / tasks[task]
    spec = json.loads((folder / "task.json").read_text())
    m = parse_manifest(yaml.safe_load(resolved.read_text()), str(resolved))
    mi = init_mitsuba(m.render.variant)
    up = {k: Path(v) for k, v in spec["upstream"].items()}
    rfolder = run / "train_r" / up["r"]
    gfolder = run / "groundtruth"
    rmodel = RModel.load(rfolder)
    net, meta = load_q(folder / Q_WEIGHTS)
    qmodel = QModel(net, Normalization.from_json(meta["normalization"]))
    limits = Limits.from_manifest(m.hierarchy)
    cfg = m.train_q
    per_crop, steps = [], []
    for tid in spec["inputs"]["test"]:
        crop = gfolder / up[f"test/{tid}"]
        seed = uint32_seed(m.seed, "train_q", spec["task"], "env", crop.name,
                           *((salt,) if salt else ()))
        env = Environment(mi, crop, m.hierarchy.tile_size, rmodel, limits, m.networks.q.gamma,
                          m.render.max_depth, m.render.rays_per_batch, seed)
        scores, res = compare_partitions(env, qmodel, cfg.stop_fraction,
                                         m.hierarchy.initial_depth, m.eval.alpha_max,
                                         actions_per_step=actions_per_step,
                                         block_stop=block_stop)
        per_crop.append({k: v for k, v in scores.items() if not k.startswith("_")})
        steps.append(res.steps)
    fig10 = summarize(per_crop)
    stored = json.loads((folder / "metrics.json").read_text()).get("fig10", {})
    return {"bench": "fig10", "run": str(run), "task": str(folder.name),
            "actions_per_step": actions_per_step, "block_stop": block_stop, "salt": salt,
            "crops": len(per_crop), "steps": steps, "fig10": fig10,
            "stored": {"ratio": stored.get("ratio"),
                       "partitions": stored.get("partitions")}}
