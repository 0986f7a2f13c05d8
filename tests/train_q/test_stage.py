"""The train_q stage's tasks: one task on the named R-network, clear errors otherwise."""

from __future__ import annotations

import pytest

from pipeline.errors import InputError
from pipeline.runner import StageOutputs
from pipeline.train_q.stage import TrainQStage, _spread


def test_bad_inputs_are_clear_errors(tiny_groundtruth, tmp_path):
    m, out, _ = tiny_groundtruth
    gt = StageOutputs.load(out, "groundtruth")
    r = StageOutputs("train_r", tmp_path, {"image-direction": tmp_path / "x"})
    bad = m.model_copy(update={"train_q": m.train_q.model_copy(update={"r_network": "nope"})})
    with pytest.raises(InputError, match="train_q.r_network: 'nope'"):
        TrainQStage().tasks(bad, {"groundtruth": gt, "train_r": r})
    with pytest.raises(InputError, match="0 test crops"):  # the tiny run has no test split
        TrainQStage().tasks(m, {"groundtruth": gt, "train_r": r})


def test_spread_takes_every_part_of_the_list():
    ids = [f"s{i:02d}" for i in range(20)]
    assert _spread(ids, 30) == ids
    picked = _spread(ids, 5)
    assert picked[0] == "s00" and picked[-1] == "s19" and len(picked) == 5
