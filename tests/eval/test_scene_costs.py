"""The gates' measurements kept between evaluations of a scene."""

from __future__ import annotations

from pipeline.eval.scene_costs import load_costs, save_costs


def test_gate_costs_round_trip_merge_and_survive_a_bad_file(tmp_path):
    """Only ``gate:`` numbers are kept; a later save merges over the earlier one; no cache or
    an unreadable entry is {} (measured again), never an error."""
    shared = {"gate:cost_ratio:pixel": 1.1, "gate:probe_s": 3.5, "headroom": {"x": 1},
              "checkpoint": object(), "gate:note": "text"}
    save_costs(tmp_path, "k", shared)
    assert load_costs(tmp_path, "k") == {"gate:cost_ratio:pixel": 1.1, "gate:probe_s": 3.5}
    save_costs(tmp_path, "k", {"gate:cost_ratio:tile": 0.9, "gate:probe_s": 2.0})
    assert load_costs(tmp_path, "k") == {"gate:cost_ratio:pixel": 1.1,
                                         "gate:cost_ratio:tile": 0.9, "gate:probe_s": 2.0}
    assert load_costs(tmp_path, "other") == {} and load_costs(None, "k") == {}
    save_costs(None, "k", shared)  # no cache: nothing written, no error
    (tmp_path / "k.gate.json").write_text("{not json")
    assert load_costs(tmp_path, "k") == {}
