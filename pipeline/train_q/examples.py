"""States and their exhaustively evaluated blocks (paper section 6.1; DESIGN.md section 6).

Per crop: ``states_per_crop`` states per tile, each a random walk of 0 to ``walk_steps`` random
valid actions from the initial state (depth 1, 1 sample per block), so the states cover what the
adaptive sampler meets - deeper, denser, mixed; in each, ``blocks_per_state`` random leaves get
both actions evaluated with two-step targets (``Environment.evaluate``). One ``.npz`` per crop
in a folder, written atomically, so a killed run resumes at the next crop. The pre-training
uses the train split's, the held-out ranking the test split's.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from pipeline.adaptive.qfeatures import block_features
from pipeline.storage import atomic_write_bytes
from pipeline.train_q.environment import Environment

FIELDS = ("x", "target", "reward", "noise", "valid", "mask", "depth", "spb", "state")


def crop_examples(env: Environment, rng: np.random.Generator, states_per_crop: int,
                  walk_steps: int, blocks_per_state: int) -> dict[str, np.ndarray] | None:
    """The examples of one crop (module docstring); None when it has no valid pixel."""
    tiles = [t for t in range(env.tiles.tiles) if env.tiles.valid[t].any()]
    if not tiles:
        return None
    init = env.initial(tiles)
    states = [s.copy() for s in init for _ in range(states_per_crop)]
    steps = rng.integers(0, walk_steps + 1, size=len(states))
    env.random_walks(states, steps.tolist(), rng)
    pairs, owner = [], []
    for si, st in enumerate(states):
        keys = [int(k) for k in st.leaf_keys().tolist() if any(st.valid_actions(int(k)))]
        pick = rng.choice(len(keys), size=min(blocks_per_state, len(keys)), replace=False)
        pairs += [(st, keys[i]) for i in sorted(pick)]
        owner += [si] * len(pick)
    if not pairs:
        return None
    evs = env.evaluate(pairs, noise=True)
    x = block_features(env.tiles, pairs, env.rmodel.rec.norm).numpy()
    area = np.array([e.area for e in evs])[:, None, None]
    return {
        "x": x.astype(np.float16),
        "target": (np.stack([e.target.T for e in evs]) / area).astype(np.float32),
        "reward": (np.stack([e.reward.T for e in evs]) / area).astype(np.float32),
        "noise": (np.stack([e.noise.T for e in evs]) / area).astype(np.float32),
        "valid": np.stack([e.valid for e in evs]),
        "mask": np.stack([st.valid for st, _ in pairs]),
        "depth": np.array([int(k) >> 40 for _, k in pairs], np.int32),
        "spb": np.array([st.spb[k] for st, k in pairs], np.int32),
        "state": np.array(owner, np.int32),
    }


def save(path: Path, arrays: dict[str, np.ndarray] | None) -> None:
    buf = io.BytesIO()
    np.savez(buf, **(arrays or {"empty": np.zeros(0)}))
    atomic_write_bytes(path, buf.getvalue())


def load(paths: list[Path]) -> dict[str, np.ndarray]:
    """Every example of ``paths`` stacked (``state`` made unique across files)."""
    parts: dict[str, list[np.ndarray]] = {k: [] for k in FIELDS}
    offset = 0
    for p in paths:
        with np.load(p) as f:
            if "x" not in f:
                continue
            for k in FIELDS:
                a = f[k]
                parts[k].append(a + offset if k == "state" else a)
            offset += int(f["state"].max()) + 1
    if not parts["x"]:
        raise ValueError("no examples")
    return {k: np.concatenate(v) for k, v in parts.items()}
