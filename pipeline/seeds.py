"""Seeds: every random choice derives from the manifest seed and the task's identity.

``task_seed_sequence(seed, "groundtruth", "living-room.3", "crop-2")`` is a numpy SeedSequence whose
spawn key is a hash of the identity, so the same identity gets the same stream on any machine, in
any worker, in any order, and never shares a stream with another identity. No global RNG state.
"""

from __future__ import annotations

import hashlib
import json

import numpy as np


def _identity_words(identity: tuple[object, ...]) -> tuple[int, ...]:
    blob = json.dumps([str(x) for x in identity], separators=(",", ":")).encode()
    digest = hashlib.sha256(blob).digest()
    return tuple(int.from_bytes(digest[i : i + 4], "little") for i in range(0, 16, 4))


def task_seed_sequence(seed: int, *identity: object) -> np.random.SeedSequence:
    """The seed sequence of one task (or any named sub-part of one)."""
    return np.random.SeedSequence(entropy=int(seed), spawn_key=_identity_words(identity))


def task_rng(seed: int, *identity: object) -> np.random.Generator:
    """A PCG64 generator for ``identity`` under the manifest ``seed``."""
    return np.random.Generator(np.random.PCG64(task_seed_sequence(seed, *identity)))


def uint32_seed(seed: int, *identity: object) -> int:
    """A 32-bit seed (e.g. for a Mitsuba sampler) for ``identity`` under ``seed``."""
    return int(task_seed_sequence(seed, *identity).generate_state(1, dtype=np.uint32)[0])
