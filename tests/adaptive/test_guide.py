"""The learned field as a guide: leaves painted on the finest grid, the GT on the same
partition, the selection probability from the field."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.adaptive.guide import leaf_map
from pipeline.adaptive.state import Limits, TileState
from pipeline.directions import blocks as B
from pipeline.directions.hierarchy import Hierarchy


def _state(refine: list[tuple[int, int, int]]) -> TileState:
    st = TileState(0, 4, np.ones(4, bool), Limits(3, 16, 40))
    st.hierarchy = Hierarchy.uniform(1)
    for d, u, v in refine:
        st.hierarchy.refine(d, u, v)
    return st


def test_leaf_map_covers_each_cell_with_its_leaf():
    st = _state([(1, 0, 0), (2, 1, 2)])
    m = leaf_map(st, 3)
    keys = st.leaf_keys()
    assert m.shape == (64, 64) and m.min() == 0 and m.max() == len(keys) - 1
    d, iu, iv = B.unpack_key(keys)
    area = np.bincount(m.ravel(), minlength=len(keys)) / 64**2
    assert np.allclose(area, B.block_area(d))  # each leaf covers exactly its block
    j = int(np.flatnonzero((d == 3) & (iu == 4) & (iv == 8))[0])
    assert m[4, 8] == j


def test_partition_values_average_over_leaves():
    from pipeline.adaptive.guide import LearnedField, partition_values

    st = _state([(1, 3, 3)])
    lmap = leaf_map(st, 3)
    rng = np.random.default_rng(0)
    fine = rng.random((2, 4096))
    field = LearnedField(3, np.zeros((2, 4096)), np.ones(2, bool), np.zeros((2, 3)), [lmap],
                         np.zeros(2, np.int64), np.zeros(2), np.array([len(st.leaf_keys())]))
    out = partition_values(field, fine)
    _, hu, hv = Hierarchy.uniform(3).leaves
    cell_leaf = lmap[hu, hv]
    for j in range(cell_leaf.max() + 1):
        cells = cell_leaf == j
        assert np.allclose(out[:, cells], fine[:, cells].mean(1, keepdims=True))
    assert np.isclose(out.mean(), fine.mean())  # leaves of equal-area cells keep the integral


def test_partition_grid_averages_each_channel_over_the_leaves():
    """The RGB grid (rows u, columns v) of the preview on a partition: each leaf's cells hold
    the leaf's mean, per channel."""
    from pipeline.adaptive.guide import LearnedField, partition_grid

    st = _state([(1, 3, 3), (2, 13, 13)])
    lmap = leaf_map(st, 3)
    grid = np.random.default_rng(1).random((2, 64, 64, 3)).astype(np.float32)
    field = LearnedField(3, np.zeros((2, 4096)), np.ones(2, bool), np.zeros((2, 3)), [lmap],
                         np.zeros(2, np.int64), np.zeros(2), np.array([len(st.leaf_keys())]))
    out = partition_grid(field, grid)
    for j in (0, int(lmap[13, 13]), int(lmap.max())):
        cells = lmap == j
        assert np.allclose(out[:, cells], grid[:, cells].mean(1, keepdims=True), atol=1e-6)
    assert np.allclose(out.mean(axis=(1, 2)), grid.mean(axis=(1, 2)), atol=1e-5)


def test_field_alpha_bounds_and_invalid_pixels(mi):
    from pipeline.adaptive.guide import field_alpha
    from tests.render.cornell import cornell

    scene = cornell(mi, "glossy", 12)
    n = 144
    rng = np.random.default_rng(1)
    values = rng.exponential(size=(n, 4096))
    valid = np.ones(n, bool)
    valid[:10] = False
    normals = np.tile([0.0, 0.0, 1.0], (n, 1)).astype(np.float32)
    a = field_alpha(mi, scene, values, 3, normals, valid, 0.5, seed=2, n_bsdf=8, n_guide=8)
    assert a.alpha.shape == (n,) and np.all(a.alpha[:10] == 0)
    assert np.all((a.alpha >= 0) & (a.alpha <= 0.5))
    assert np.all(np.isfinite(a.var_bsdf)) and np.all(a.var_guided >= 0)


@pytest.mark.parametrize("bad", ["missing", "empty"])
def test_a_bad_checkpoint_folder_is_an_input_error(tmp_path, bad):
    from pipeline.adaptive.checkpoint import load_checkpoint
    from pipeline.errors import InputError

    folder = tmp_path / "none" if bad == "missing" else tmp_path
    with pytest.raises(InputError, match="q.safetensors"):
        load_checkpoint(folder)


@pytest.mark.parametrize("name, damage", [
    ("q.safetensors", "truncate"), ("q.safetensors", "garbage"),
    ("r/weights.safetensors", "truncate"), ("card.json", "truncate"),
])
def test_an_unreadable_checkpoint_file_is_an_input_error_naming_it(tmp_path, name, damage):
    import shutil

    from pipeline.adaptive.checkpoint import SHIPPED, load_checkpoint
    from pipeline.errors import InputError

    folder = tmp_path / "ck"
    shutil.copytree(SHIPPED, folder)
    f = folder / name
    data = f.read_bytes()
    f.write_bytes(data[: len(data) // 3] if damage == "truncate" else b"\x07" * len(data))
    with pytest.raises(InputError) as e:
        load_checkpoint(folder)
    line = str(e.value)
    assert str(f) in line and "unreadable" in line and "\n" not in line


def test_the_shipped_checkpoint_loads_with_its_card():
    from pipeline.adaptive.checkpoint import SHIPPED, load_checkpoint

    ck = load_checkpoint()
    assert ck.folder == SHIPPED and (SHIPPED / "MODEL_CARD.md").is_file()
    card = ck.card
    assert card["size"]["bytes"] < 5e6 and card["tile_size"] == ck.tile
    for key in ("manifest_sha256", "r_task", "q_task", "r_crops", "q_crops"):
        assert card["trained_on"][key]
    assert card["steps"]["r_adam_steps"] > 0 and card["steps"]["q_pretrain_steps"] > 0
    assert card["command"].startswith("python -m pipeline ship-checkpoint")
    assert ck.limits.max_depth >= 1 and ck.seconds_per_pixel > 0


def test_the_predicted_time_follows_the_cards_measured_curve(tmp_path):
    """A card with a ``bench learned-cost`` curve predicts each film's time from it (log-pixel
    interpolation, held at the ends); without one, from its seconds a pixel; a file that is not
    such a result is an input error naming it."""
    import dataclasses
    import json

    from pipeline.adaptive.checkpoint import cost_curve, load_checkpoint
    from pipeline.errors import InputError

    bench = tmp_path / "cost.json"
    bench.write_text(json.dumps({"scene": "s", "threads": 2, "widths": [
        {"pixels": 10_000, "s_per_mp": 3000.0, "rays_per_px": 500.0},
        {"pixels": 40_000, "s_per_mp": 2000.0, "rays_per_px": 600.0}]}))
    ck = load_checkpoint()
    flat = dataclasses.replace(ck, card={"seconds_per_pixel": 1e-3})
    assert flat.predicted_seconds(5000) == pytest.approx(5.0)
    curved = dataclasses.replace(ck, card={"cost_curve": cost_curve(bench)})
    assert curved.predicted_seconds(10_000) == pytest.approx(30.0)
    assert curved.predicted_seconds(20_000) == pytest.approx(2500.0 * 0.02)
    assert curved.predicted_seconds(1_000_000) == pytest.approx(2000.0)
    bad = tmp_path / "bad.json"
    bad.write_text("{}")
    with pytest.raises(InputError, match=str(bad)):
        cost_curve(bad)


def test_the_r_only_field_is_predicted_from_its_own_curve(tmp_path):
    """``ours-r-only``'s field (uniform blocks) has its own measured curve on the card, scaled
    up where it draws more samples a block than it was measured at (never down); a card
    without one predicts it as Algorithm 2's. ``update_cost_curves`` rewrites card.json and
    MODEL_CARD.md of a checkpoint folder and refuses a curve of the other kind, naming it."""
    import dataclasses
    import json
    import shutil

    from pipeline.adaptive.checkpoint import (
        CARD,
        cost_curve,
        load_checkpoint,
        update_cost_curves,
    )
    from pipeline.errors import InputError

    def bench(name, s_per_mp, spb):
        path = tmp_path / name
        path.write_text(json.dumps({"scene": "s", "threads": 2, "uniform_spb": spb, "widths": [
            {"pixels": 10_000, "s_per_mp": s_per_mp, "rays_per_px": 256.0}]}))
        return path

    a2, uni = bench("a2.json", 2000.0, None), bench("uniform.json", 600.0, 16)
    ck = load_checkpoint()
    card = {"cost_curve": cost_curve(a2), "cost_curve_uniform": cost_curve(uni)}
    both = dataclasses.replace(ck, card=card)
    assert both.predicted_seconds(10_000) == pytest.approx(20.0)
    assert both.predicted_seconds(10_000, 16) == pytest.approx(6.0)
    assert both.predicted_seconds(10_000, 32) == pytest.approx(12.0)
    assert both.predicted_seconds(10_000, 4) == pytest.approx(6.0)
    only_a2 = dataclasses.replace(ck, card={"cost_curve": cost_curve(a2)})
    assert only_a2.predicted_seconds(10_000, 16) == pytest.approx(20.0)

    folder = tmp_path / "ck"
    shutil.copytree(ck.folder, folder)
    before = {p.name: p.read_bytes() for p in folder.rglob("*") if p.is_file()}
    got = update_cost_curves(folder, "cmd", cost_uniform=uni)
    assert got["cost_curve_uniform"]["uniform_spb"] == 16 and got["cost_command"] == "cmd"
    assert json.loads((folder / CARD).read_text()) == got
    assert "uniform depth-1 blocks of 16 samples" in (folder / "MODEL_CARD.md").read_text()
    after = {p.name: p.read_bytes() for p in folder.rglob("*") if p.is_file()}
    assert {k for k in before if before[k] != after[k]} == {CARD, "MODEL_CARD.md"}
    assert load_checkpoint(folder).predicted_seconds(10_000, 16) == pytest.approx(6.0)
    with pytest.raises(InputError, match="a2.json"):
        update_cost_curves(folder, "cmd", cost_uniform=a2)
    with pytest.raises(InputError, match="uniform.json"):
        update_cost_curves(folder, "cmd", cost=uni)
    assert json.loads((folder / CARD).read_text()) == got
