"""Blocks of the direction square (DESIGN.md section 3, paper section 3).

A block is ``(depth, iu, iv)``: at depth d the square is cut into ``4^d x 4^d`` equal blocks, so a
block covers ``[iu / 4^d, (iu + 1) / 4^d) x [iv / 4^d, (iv + 1) / 4^d)`` and has area ``16^-d``
(the root is depth 0). One refinement splits a block into its 4 x 4 children. All functions are
vectorized over numpy arrays of ids. A block's value is the cosine-weighted mean incident radiance
over it, so ``integral of L_i cos d(omega) over the block = pi * area * value``.

A block packs into one int64 key ``depth << 40 | iu << 20 | iv`` (depth <= 10) for sorting and
dictionaries.
"""

from __future__ import annotations

import numpy as np

CHILDREN = 16
SPLIT = 4
MAX_KEY_DEPTH = 10
_SHIFT = 20
_MASK = (1 << _SHIFT) - 1


def blocks_per_axis(depth: np.ndarray | int) -> np.ndarray:
    return np.left_shift(1, 2 * np.asarray(depth, dtype=np.int64))


def block_area(depth: np.ndarray | int) -> np.ndarray:
    """Area of a depth-d block in square measure: 16^-d."""
    return np.ldexp(1.0, -4 * np.asarray(depth, dtype=np.int64))


def block_bounds(depth, iu, iv) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(u0, u1, v0, v1) of blocks."""
    inv = np.ldexp(1.0, -2 * np.asarray(depth, dtype=np.int64))
    iu, iv = np.asarray(iu, dtype=np.float64), np.asarray(iv, dtype=np.float64)
    return iu * inv, (iu + 1) * inv, iv * inv, (iv + 1) * inv


def parent(depth, iu, iv) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    depth = np.asarray(depth, dtype=np.int64)
    if np.any(depth < 1):
        raise ValueError("the root block (depth 0) has no parent")
    return depth - 1, np.asarray(iu) // SPLIT, np.asarray(iv) // SPLIT


def children(depth, iu, iv) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The 16 children of each block: arrays of shape (..., 16), slot = 4 * a + b for child
    (4 iu + a, 4 iv + b)."""
    depth, iu, iv = (np.asarray(x, dtype=np.int64)[..., None] for x in (depth, iu, iv))
    slot = np.arange(CHILDREN)
    return (np.broadcast_to(depth + 1, depth.shape[:-1] + (CHILDREN,)),
            SPLIT * iu + slot // SPLIT, SPLIT * iv + slot % SPLIT)


def contains(depth, iu, iv, depth2, iu2, iv2) -> np.ndarray:
    """True where block 2 lies inside (or equals) block 1."""
    depth, depth2 = np.asarray(depth, dtype=np.int64), np.asarray(depth2, dtype=np.int64)
    shift = 2 * (depth2 - depth)
    ok = shift >= 0
    shift = np.maximum(shift, 0)
    return ok & (np.right_shift(iu2, shift) == iu) & (np.right_shift(iv2, shift) == iv)


def block_key(depth, iu, iv) -> np.ndarray:
    depth = np.asarray(depth, dtype=np.int64)
    if np.any(depth > MAX_KEY_DEPTH):
        raise ValueError(f"block keys support depth <= {MAX_KEY_DEPTH}")
    return (depth << (2 * _SHIFT)) | (np.asarray(iu, dtype=np.int64) << _SHIFT) | np.asarray(
        iv, dtype=np.int64)


def unpack_key(key) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    key = np.asarray(key, dtype=np.int64)
    return key >> (2 * _SHIFT), (key >> _SHIFT) & _MASK, key & _MASK
