"""What the last, smaller render of a budget changes: Mitsuba's ``path`` rendered to one time
budget on a scene at 256 px, alternately without it (``TAIL_MARGIN = 0``: the rounds stop
where the next whole one would overrun) and with it; each run's spp, time and rounds, as JSON
(``docs/paper-regime.md``).
Usage: ``PYTHONPATH=. python tools/pilots/budget_tail.py SCENE BUDGET_S RUNS``."""

from __future__ import annotations

import json
import sys
import tempfile
import time
from pathlib import Path


def main(scene_spec: str, budget: float, runs: int) -> None:
    from pipeline.render.variant import init_mitsuba

    mi = init_mitsuba("llvm_ad_rgb", source="x")
    import pipeline.eval.budget as budgets
    from pipeline.eval.scene_eval import prepare_scene
    from pipeline.manifest.schema import EvalConfig
    from pipeline.render.scenes import load_scene

    xml, _ = prepare_scene(scene_spec, Path(tempfile.mkdtemp()), EvalConfig(width=256))
    scene = load_scene(str(xml))
    path = mi.load_dict({"type": "path", "max_depth": 8})
    budgets.render_image(mi, scene, path, 4, 0)  # compile before the clock
    out: dict = {"scene": scene_spec, "budget_s": budget, "with_tail": [], "without_tail": []}
    for i in range(runs):
        for key, margin in (("without_tail", 0.0), ("with_tail", 0.9)):
            budgets.TAIL_MARGIN = margin
            r = budgets.render_budget(mi, scene, path, budget, 100 + i, time.perf_counter())
            out[key].append({"spp": r.spp, "time_s": round(r.time_s, 3),
                             "rounds": len(r.rounds), "spp_round": r.spp_round,
                             "tail_spp": r.extra.get("tail_spp")})
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main(sys.argv[1], float(sys.argv[2]), int(sys.argv[3]))
