"""Training the Q-network: deterministic pre-training, then Algorithm 1 (paper sections 5.2 and
6.1; DESIGN.md section 6).

**Pre-training** regresses both actions' two-step targets ``Q'`` (``examples``) at every valid
pixel and valid action: the squared error in ``networks.qnet.encode_q`` units, per pixel and
for each block's mean over its pixels (``loss_of``), Adam at the manifest's learning rate,
random minibatches.

**Fine-tuning (Algorithm 1)**: episodes on train crops from the initial state. At each step the
agent takes the tile's most valuable valid action by the current Q-values (a random valid one
with probability epsilon), the environment performs it and measures the two-step targets of
both actions on that block (``Environment.evaluate``), the block's features and targets go into
a replay memory (filled with the pre-training's examples at the start), and
``train_per_action`` random minibatches from the memory train the network. Only the blocks the
action changed are evaluated again (as Algorithm 2 does). Storing the taken action's target
alone collapsed the first cpu run: its policy resampled, the memory filled with resample
targets, and after 480 actions the network refined 3.5 % of the time and ranked the held-out
actions no better than chance (docs/train_q.md).

Both phases checkpoint in their own work folder (network, Adam moments, step, the replay memory
and the generator's state), log scalars to TensorBoard, and resume after a kill.
"""

from __future__ import annotations

import io
import pickle
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from pipeline.adaptive.algorithm2 import QModel
from pipeline.adaptive.qfeatures import block_features
from pipeline.adaptive.state import RESAMPLE
from pipeline.distributed import SINGLE, World, global_sum, sharded
from pipeline.manifest.schema import QNetworkConfig, TrainQConfig
from pipeline.networks.qnet import QNetwork, decode_q, encode_q
from pipeline.runner.checkpoint import load_checkpoint, save_checkpoint


@dataclass
class Curve:
    steps: list[int] = field(default_factory=list)
    loss: list[float] = field(default_factory=list)

    def add(self, step: int, loss: float) -> None:
        self.steps.append(int(step))
        self.loss.append(float(loss))


TILE_WEIGHT = 1.0
"""Weight of the tile term of ``loss_of``."""


def loss_of(net: QNetwork, x: torch.Tensor, target: torch.Tensor, weight: torch.Tensor
            ) -> torch.Tensor:
    """Squared error in encoded units over the entries with ``weight`` (B, 2, P) > 0, per
    pixel, plus ``TILE_WEIGHT`` times the same for each block's mean over its pixels (decoded,
    averaged, encoded again): Algorithm 2 ranks the tile's sums, which per-pixel noise in the
    targets hides from a per-pixel loss alone."""
    y = net(x).flatten(2)  # (B, 2, P)
    ok = torch.isfinite(target)
    weight = torch.where(ok, weight, torch.zeros_like(weight))
    t = torch.where(ok, target, torch.zeros_like(target))
    # Counts over the global batch in a data-parallel step (distributed.world).
    pixel = ((y - encode_q(t)) ** 2 * weight).sum() / global_sum(weight.sum()).clamp(min=1)
    n = weight.sum(2)
    has = n > 0
    blocks = global_sum(has.sum().to(y.dtype))
    if not blocks > 0:
        return pixel
    mean_y = (decode_q(y) * weight).sum(2) / n.clamp(min=1)
    mean_t = (t * weight).sum(2) / n.clamp(min=1)
    sq = (encode_q(mean_y) - encode_q(mean_t)) ** 2
    tile = torch.where(has, sq, torch.zeros_like(sq)).sum() / blocks
    return pixel + TILE_WEIGHT * tile


def _batch(ex: dict[str, np.ndarray], idx: np.ndarray, device: str
           ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    x = torch.as_tensor(ex["x"][idx].astype(np.float32), device=device)
    t = torch.as_tensor(ex["target"][idx], device=device)
    w = (ex["valid"][idx][:, :, None] & ex["mask"][idx][:, None, :]).astype(np.float32)
    return x, t, torch.as_tensor(w, device=device)


def _state_bytes(obj: dict[str, Any]) -> bytes:
    buf = io.BytesIO()
    torch.save(obj, buf)
    return buf.getvalue()


def _load_state(b: bytes) -> dict[str, Any]:
    return torch.load(io.BytesIO(b), weights_only=False)


def _restore(blob: bytes, net: QNetwork, opt: torch.optim.Optimizer,
             rng: np.random.Generator) -> dict[str, Any]:
    """Network, Adam and generator from a checkpoint's state; the rest of it returned."""
    s = _load_state(blob)
    net.load_state_dict(s["net"])
    opt.load_state_dict(s["opt"])
    rng.bit_generator.state = s["rng"]
    return s


def _step(net: QNetwork, opt: torch.optim.Optimizer, loss: torch.Tensor,
          world: World = SINGLE) -> None:
    opt.zero_grad()
    world.backward(loss)
    torch.nn.utils.clip_grad_norm_(net.parameters(), 10.0)
    opt.step()


def pretrain(net: QNetwork, ex: dict[str, np.ndarray], qcfg: QNetworkConfig,
             cfg: TrainQConfig, rng: np.random.Generator, work: Path, device: str = "cpu",
             writer: Any = None, progress: Callable[..., Any] | None = None,
             world: World = SINGLE) -> Curve:
    """The deterministic pre-training (module docstring); resumes from ``work``. In a
    data-parallel ``world`` every process draws the same minibatch and computes its shard;
    rank 0 alone checkpoints (``pretrain_in``)."""
    work.mkdir(parents=True, exist_ok=True)
    opt = torch.optim.Adam(net.parameters(), lr=qcfg.learning_rate)
    curve, step = Curve(), 0
    ck = load_checkpoint(work)
    if ck is not None:
        step, blob = ck
        curve = _restore(blob, net, opt, rng)["curve"]
    n = len(ex["x"])
    bar = progress(total=cfg.pretrain_steps, desc="pretrain", initial=step) if progress else None
    model = world.wrap(net)
    shard = world.shard(min(cfg.batch_size, n))
    net.train()
    running = []
    while step < cfg.pretrain_steps:
        idx = rng.choice(n, size=min(cfg.batch_size, n), replace=False)
        x, t, w = _batch(ex, idx[shard], device)
        with sharded(world):
            loss = loss_of(model, x, t, w)
        _step(net, opt, loss, world)
        step += 1
        running.append(world.total(float(loss.detach())))
        if step % cfg.log_every == 0:
            curve.add(step, float(np.mean(running)))
            if writer is not None:
                writer.add_scalar("pretrain/loss", curve.loss[-1], step)
            running = []
        if world.main and (step % cfg.checkpoint_every == 0 or step == cfg.pretrain_steps):
            save_checkpoint(work, step, _state_bytes(
                {"net": net.state_dict(), "opt": opt.state_dict(),
                 "rng": rng.bit_generator.state, "curve": curve}))
        if bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    net.eval()
    return curve


def pretrain_in(world: World, state: dict[str, torch.Tensor], qcfg: QNetworkConfig,
                channels: int, ex: dict[str, np.ndarray], cfg: TrainQConfig,
                rng_state: dict[str, Any], work: Path
                ) -> tuple[dict[str, torch.Tensor], Curve]:
    """``pretrain`` as a process of ``world`` (``distributed.launch``'s entry), from the
    network's ``state`` and the generator's state; returns the trained state (on the CPU) and
    the curve."""
    net = QNetwork(qcfg, channels).to(world.device)
    net.load_state_dict(state)
    rng = np.random.default_rng()
    rng.bit_generator.state = rng_state
    curve = pretrain(net, ex, qcfg, cfg, rng, work, world.device, world=world)
    return {k: v.cpu() for k, v in net.state_dict().items()}, curve


@dataclass
class Replay:
    """A bounded replay memory of (block features, targets of both actions, entry weights)."""

    size: int
    x: list[np.ndarray] = field(default_factory=list)
    target: list[np.ndarray] = field(default_factory=list)
    weight: list[np.ndarray] = field(default_factory=list)
    added: int = 0

    def add(self, x: np.ndarray, target: np.ndarray, weight: np.ndarray) -> None:
        """``target`` and ``weight`` (2, P): both actions' Q' and which entries count."""
        item = (x.astype(np.float16), target.astype(np.float32), weight.astype(np.float32))
        if len(self.x) < self.size:
            for lst, v in zip((self.x, self.target, self.weight), item, strict=True):
                lst.append(v)
        else:  # ring buffer: the oldest goes first
            i = self.added % self.size
            self.x[i], self.target[i], self.weight[i] = item
        self.added += 1

    def batch(self, rng: np.random.Generator, n: int, device: str
              ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        idx = rng.choice(len(self.x), size=min(n, len(self.x)), replace=False)
        x = torch.as_tensor(np.stack([self.x[i] for i in idx]).astype(np.float32),
                            device=device)
        t = torch.as_tensor(np.stack([self.target[i] for i in idx]), device=device)
        w = torch.as_tensor(np.stack([self.weight[i] for i in idx]), device=device)
        return x, t, w


def choose(st, q: dict[int, np.ndarray], rng: np.random.Generator, epsilon: float
           ) -> tuple[int, int] | None:
    """Epsilon-greedy over the tile's valid (leaf, action) pairs by the tile's Q sums."""
    cands = []
    for k, v in q.items():
        ok = st.valid_actions(k)
        for a in (0, 1):
            if ok[a]:
                cands.append((float(v[st.valid, a].sum()), k, a))
    if not cands:
        return None
    if rng.random() < epsilon:
        _, k, a = cands[rng.integers(len(cands))]
    else:
        _, k, a = max(cands)
    return k, a


def finetune(net: QNetwork, envs: Callable[[int], Any], n_crops: int, qcfg: QNetworkConfig,
             cfg: TrainQConfig, rng: np.random.Generator, work: Path, device: str = "cpu",
             writer: Any = None, progress: Callable[..., Any] | None = None,
             seed_examples: dict[str, np.ndarray] | None = None
             ) -> tuple[Curve, dict[str, float]]:
    """Algorithm 1 (module docstring). ``envs(i)`` gives the environment of train crop i;
    ``seed_examples`` (the pre-training's) fill the replay memory at the start.
    Returns the loss curve (per action) and counts (actions taken, refine share, seconds)."""
    work.mkdir(parents=True, exist_ok=True)
    opt = torch.optim.Adam(net.parameters(), lr=qcfg.learning_rate)
    replay = Replay(cfg.replay_size)
    curve, episode, taken, refines, t_spent = Curve(), 0, 0, 0, 0.0
    ck = load_checkpoint(work)
    if ck is not None:
        episode, blob = ck
        s = _restore(blob, net, opt, rng)
        replay = pickle.loads(s["replay"])
        curve, taken, refines, t_spent = s["curve"], s["taken"], s["refines"], s["seconds"]
    elif seed_examples is not None:  # a resumed run has the memory from its checkpoint
        n = len(seed_examples["x"])
        for i in rng.choice(n, size=min(n, cfg.replay_size), replace=False):
            w = seed_examples["valid"][i][:, None] & seed_examples["mask"][i][None, :]
            replay.add(seed_examples["x"][i], seed_examples["target"][i], w)
    bar = (progress(total=cfg.finetune_episodes, desc="finetune", initial=episode, unit="ep")
           if progress else None)
    while episode < cfg.finetune_episodes:
        t0 = time.perf_counter()
        env = envs(int(rng.integers(n_crops)))
        tiles = [t for t in range(env.tiles.tiles) if env.tiles.valid[t].any()]
        if tiles:
            st = env.initial([tiles[int(rng.integers(len(tiles)))]])[0]
            qm = QModel(net.eval(), env.rmodel.rec.norm, device)
            q = dict(zip(st.leaf_keys().tolist(),
                         qm.values(env.tiles, [(st, int(k)) for k in st.leaf_keys()]),
                         strict=True))
            while st.actions < env.limits.max_actions:
                pick = choose(st, q, rng, qcfg.epsilon)
                if pick is None:
                    break
                key, a = pick
                # Both actions on the chosen block: the replay then never holds one action only
                # (a policy that resamples would otherwise teach the network resample targets
                # alone, and it forgets refine).
                ev = env.evaluate([(st, key)])[0]
                x = block_features(env.tiles, [(st, key)], qm.norm).numpy()[0]
                replay.add(x, ev.target.T / ev.area, ev.valid[:, None] & st.valid[None, :])
                st = ev.successors[a]
                taken += 1
                refines += int(a != RESAMPLE)
                net.train()
                for _ in range(cfg.train_per_action):
                    xb, tb, wb = replay.batch(rng, cfg.batch_size, device)
                    loss = loss_of(net, xb, tb, wb)
                    _step(net, opt, loss)
                net.eval()
                curve.add(taken, float(loss.detach()))
                if writer is not None and taken % cfg.log_every == 0:
                    writer.add_scalar("finetune/loss", float(loss.detach()), taken)
                if a == RESAMPLE:
                    changed = [key]
                else:
                    del q[key]
                    changed = [int(k) for k in st.leaf_keys().tolist() if k not in q]
                for k, v in zip(changed, qm.values(env.tiles, [(st, k) for k in changed]),
                                strict=True):
                    q[k] = v
        episode += 1
        t_spent += time.perf_counter() - t0
        save_checkpoint(work, episode, _state_bytes(
            {"net": net.state_dict(), "opt": opt.state_dict(), "rng": rng.bit_generator.state,
             "replay": pickle.dumps(replay), "curve": curve, "taken": taken,
             "refines": refines, "seconds": t_spent}))
        if bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    net.eval()
    return curve, {"actions": taken, "refine_share": refines / max(taken, 1),
                   "seconds": t_spent, "episodes": episode}
