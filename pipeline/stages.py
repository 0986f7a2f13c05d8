"""The stage graph, in order. A stage is listed here once it exists; the rest are not faked.

    scenegen -> groundtruth -> train_r -> train_q -> eval        (DESIGN.md section 1)
"""

from __future__ import annotations

STAGE_ORDER: tuple[str, ...] = ("scenegen", "groundtruth", "train_r", "train_q", "eval")

IMPLEMENTED: dict[str, str] = {
    "scenegen": "pipeline.scenegen.stage:ScenegenStage",
    "groundtruth": "pipeline.groundtruth.stage:GroundtruthStage",
    "train_r": "pipeline.train_r.stage:TrainRStage",
    "train_q": "pipeline.train_q.stage:TrainQStage",
    "eval": "pipeline.eval.stage:EvalStage",
}

# Other names a stage answers to on the command line.
ALIASES: dict[str, str] = {"scenes": "scenegen"}


def implemented_stages() -> list[str]:
    return [s for s in STAGE_ORDER if s in IMPLEMENTED]
