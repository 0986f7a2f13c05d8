"""The Q-learning environment on a real crop: rewards are differences of the block error, the
two-step target adds the best second action, successors are the states the actions make, and
the examples of a crop are deterministic."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.adaptive import REFINE, RESAMPLE, Limits
from pipeline.directions import blocks as B
from pipeline.train_q.environment import Environment
from pipeline.train_q.examples import crop_examples


@pytest.fixture(scope="module")
def env_factory(mi, tiny_groundtruth, untrained_rmodel):
    m, _, crops = tiny_groundtruth

    def make(seed: int = 1, gamma: float = 0.5) -> Environment:
        return Environment(mi, crops[0], m.hierarchy.tile_size, untrained_rmodel,
                           Limits(2, 4, 6), gamma, m.render.max_depth, 1 << 18, seed)
    return make


def test_rewards_and_two_step_targets(env_factory):
    env = env_factory()
    st = env.initial([0])[0]
    key = int(st.leaf_keys()[5])
    (ev,) = env.evaluate([(st, key)], noise=True)
    assert ev.valid.tolist() == [True, True]
    # r(s, a) = E_j(s) - E_j(s'), E_j over the leaves inside B_j in each state.
    e0 = env._errors([(st, [key])])[0]
    kids = [int(k) for k in B.block_key(*B.children(*B.unpack_key(key))).tolist()]
    e_res = env._errors([(ev.successors[RESAMPLE], [key])])[0]
    e_ref = env._errors([(ev.successors[REFINE], kids)])[0]
    # (float32 networks run in other batches: equal to their rounding)
    tol = 1e-4 * np.abs(e0).max()
    np.testing.assert_allclose(ev.reward[:, RESAMPLE], e0 - e_res, rtol=1e-3, atol=tol)
    np.testing.assert_allclose(ev.reward[:, REFINE], e0 - e_ref, rtol=1e-3, atol=tol)
    assert ev.successors[RESAMPLE].spb[key] == 2 and key not in ev.successors[REFINE].spb
    assert st.spb[key] == 1 and st.hierarchy.n_leaves == 16  # the state itself is untouched
    # gamma = 0: the target is the immediate reward (same seed: the same samples).
    (ev0,) = env_factory(gamma=0.0).evaluate([(env_factory(gamma=0.0).initial([0])[0], key)])
    np.testing.assert_allclose(ev0.target, ev0.reward)
    # gamma > 0 after a refine at max depth - 1: children are at the maximum depth, so the
    # second action can only resample them; the target differs from the reward by it.
    assert np.any(ev.target[:, REFINE] != ev.reward[:, REFINE])
    assert np.all(ev.noise >= 0) and np.any(ev.noise > 0)


def test_examples_are_deterministic(env_factory):
    a = crop_examples(env_factory(3), np.random.default_rng(4), 2, 3, 2)
    b = crop_examples(env_factory(3), np.random.default_rng(4), 2, 3, 2)
    assert a["x"].shape[1:] == (36, 6, 6) and len(a["x"]) == len(a["target"])
    for k in a:
        np.testing.assert_array_equal(a[k], b[k])
    assert np.all(np.isfinite(a["target"]))
