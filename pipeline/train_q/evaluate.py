"""How good the Q-network is: action ranking on held-out states, and Fig. 10 on test crops.

**Ranking** (held-out examples, ``examples`` of the test split): per block with both actions
valid, the action the network prefers (the larger tile sum of predicted ``Q'``) against the
better one by the measured two-step targets (and by the immediate rewards), with "always
refine" and a random choice (1/2) beside it; and, across the blocks of a state, Spearman's rank
correlation of the predicted and measured tile values of every valid (block, action), what the
heap of Algorithm 2 needs. Also the GT-noise check of the rewards: per depth and action, the
share of blocks whose tile reward exceeds twice its GT-noise standard deviation.

**Fig. 10** (``compare_partitions``): Algorithm 2 with the network, then the uniform and greedy
partitions at its sample counts (``adaptive.compare``), all reconstructed by the R-network and
scored against the GT.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from pipeline.adaptive.algorithm2 import QModel, adaptive_sampling
from pipeline.adaptive.compare import PartitionScore, greedy, mean_samples, score, uniform
from pipeline.networks.qnet import QNetwork, decode_q


@torch.no_grad()
def predict(net: QNetwork, ex: dict[str, np.ndarray], device: str = "cpu",
            batch: int = 64) -> np.ndarray:
    """(N, 2, P) predicted Q' of every example."""
    out = []
    for i in range(0, len(ex["x"]), batch):
        x = torch.as_tensor(ex["x"][i:i + batch].astype(np.float32), device=device)
        out.append(decode_q(net(x)).flatten(2).cpu().numpy())
    return np.concatenate(out)


def _spearman(a: np.ndarray, b: np.ndarray) -> float:
    if len(a) < 3:
        return float("nan")
    ra, rb = np.argsort(np.argsort(a)), np.argsort(np.argsort(b))
    if ra.std() == 0 or rb.std() == 0:
        return float("nan")
    return float(np.corrcoef(ra, rb)[0, 1])


def ranking(pred: np.ndarray, ex: dict[str, np.ndarray]) -> dict[str, Any]:
    """The ranking scores of the module docstring."""
    m = ex["mask"][:, None, :]
    area = 16.0 ** -ex["depth"].astype(np.float64)[:, None]  # Q = Q' dom(j)
    tp = (pred * m).sum(2) * area  # (N, 2) tile values
    tt = (ex["target"] * m).sum(2) * area
    tr = (ex["reward"] * m).sum(2) * area
    both = ex["valid"].all(1)
    pick = tp[both].argmax(1)
    best_t, best_r = tt[both].argmax(1), tr[both].argmax(1)
    rho = []
    for s in np.unique(ex["state"]):
        sel = ex["state"] == s
        v = ex["valid"][sel]
        rho.append(_spearman(tp[sel][v], tt[sel][v]))
    noise = np.sqrt(((ex["noise"] * m) ** 2).sum(2)) * area
    snr: dict[str, dict[str, float]] = {}
    for d in np.unique(ex["depth"]):
        row = {}
        for a, name in enumerate(("resample", "refine")):
            sel = (ex["depth"] == d) & ex["valid"][:, a]
            if sel.any():
                row[name] = float((np.abs(tr[sel, a]) > 2 * noise[sel, a]).mean())
                row[f"{name}_blocks"] = int(sel.sum())
        snr[str(int(d))] = row
    return {
        "blocks": int(len(both)), "blocks_with_both_actions": int(both.sum()),
        "pick_accuracy": float((pick == best_t).mean()) if both.any() else None,
        "pick_accuracy_immediate_reward": float((pick == best_r).mean()) if both.any() else None,
        "always_refine": float((best_t == 1).mean()) if both.any() else None,
        "random": 0.5,
        "network_refine_share": float((pick == 1).mean()) if both.any() else None,
        "spearman_mean": float(np.nanmean(rho)) if np.isfinite(rho).any() else None,
        "states": int(len(rho)),
        "reward_above_2_noise_sd_by_depth": snr,
    }


def compare_partitions(env, qmodel: QModel, stop_fraction: float, initial_depth: int = 1,
                       alpha_max: float = 0.8, actions_per_step: int = 1,
                       block_stop: float = 0.0) -> tuple[dict[str, PartitionScore], Any]:
    """Fig. 10 on one environment's tiles: the partitions' scores and Algorithm 2's result
    (``actions_per_step`` and ``block_stop`` as ``adaptive_sampling`` takes them)."""
    tiles = [t for t in range(env.tiles.tiles) if env.tiles.valid[t].any()]
    res = adaptive_sampling(env.source, qmodel, env.limits, initial_depth, stop_fraction, tiles,
                            rmodel=env.rmodel, actions_per_step=actions_per_step,
                            block_stop=block_stop)
    budgets = mean_samples(res.states)
    truths = [env.truth[t] for t in tiles]
    out = {"adaptive": score("adaptive", env.rmodel, env.source, res.states, truths, alpha_max,
                             res.reconstruction)}
    for d in range(1, env.limits.max_depth + 1):
        sts = uniform(env.source, env.limits, d, budgets, tiles)
        out[f"uniform-d{d}"] = score(f"uniform-d{d}", env.rmodel, env.source, sts, truths,
                                     alpha_max)
    sts = greedy(env.source, env.limits, budgets, tiles, initial_depth)
    out["greedy"] = score("greedy", env.rmodel, env.source, sts, truths, alpha_max)
    out["_greedy_states"] = sts  # type: ignore[assignment]
    return out, res


EQUAL_SAMPLES = 1.1
"""A partition counts as "at equal samples" within this factor of the adaptive's samples (a
uniform depth-3 partition needs 4096 samples a pixel whatever the budget)."""


def summarize(scores: list[dict[str, PartitionScore]]) -> dict[str, Any]:
    """Over crops: every partition's mean field error and second moment over all valid pixels,
    its samples, and ``ratio``: adaptive over the best other partition at equal samples (within
    ``EQUAL_SAMPLES``), per measure; ``ratio_all`` over every other partition."""
    names = [k for k in scores[0] if not k.startswith("_")]
    rows: dict[str, dict[str, float]] = {}
    for n in names:
        fe = np.concatenate([s[n].field_error.ravel() for s in scores])
        m2 = np.concatenate([s[n].second_moment.ravel() for s in scores])
        rows[n] = {"field_error": float(np.nanmean(fe)),
                   "field_error_median": float(np.nanmedian(fe)),
                   "second_moment": float(np.nanmean(m2)),
                   "second_moment_median": float(np.nanmedian(m2)),
                   "samples_per_pixel": float(np.mean([s[n].samples for s in scores])),
                   "leaves_per_tile": float(np.mean([s[n].leaves for s in scores]))}
    others = [n for n in names if n != "adaptive"]
    budget = rows["adaptive"]["samples_per_pixel"]
    equal = [n for n in others if rows[n]["samples_per_pixel"] <= EQUAL_SAMPLES * budget]

    def ratios(group: list[str]) -> tuple[dict[str, float], dict[str, str]]:
        if not group:
            return {}, {}
        r = {m: rows["adaptive"][m] / max(min(rows[o][m] for o in group), 1e-300)
             for m in ("field_error", "second_moment")}
        return r, {m: min(group, key=lambda o: rows[o][m]) for m in r}

    ratio, best = ratios(equal)
    ratio_all, best_all = ratios(others)
    return {"partitions": rows, "ratio": ratio, "best_other": best, "equal_samples": equal,
            "ratio_all": ratio_all, "best_other_all": best_all}
