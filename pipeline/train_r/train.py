"""Training one R-network on the train split, resumably (paper section 6.1, DESIGN.md section 5).

Each crop of the split is prepared once into a ``<crop>.npz`` (``prepare``); a step
draws its batch of examples from a generator seeded by (manifest seed, network, step), so the
batches are a function of the step alone and a run resumed from any checkpoint sees the same
batches as one that never stopped. Prepared crops are read as batches need them and kept in a
bounded cache: the split is never all in memory.

Each example's loss can be weighed by its samples per block (``loss.spb_weights``, the
manifest's ``spb_weight_exponent``); the validation loss is unweighted.

A checkpoint (``runner.checkpoint``, every ``checkpoint_every`` steps) holds the network, the
Adam state, the input normalization, the configuration, the torch RNG state, the step and, with
``keep_best``, the weights of the lowest validation loss so far, which the run returns.
TensorBoard scalars (loss, learning rate, pixels per second) go to ``work/tensorboard``, which
the task copies into its outputs at the end.
"""

from __future__ import annotations

import io
import time
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from pipeline.distributed import SINGLE, World, sharded
from pipeline.manifest.schema import RNetworkConfig, TrainRConfig
from pipeline.networks import make_r_network
from pipeline.networks.inputs import Normalization, child_counts
from pipeline.runner.checkpoint import load_checkpoint, save_checkpoint
from pipeline.train_r.augment import augment
from pipeline.train_r.examples import INPUTS, CropExamples, select_inputs
from pipeline.train_r.loss import LOSSES, spb_weights
from pipeline.train_r.prepare import HALF

NORM_CROPS = 16


class ExampleStore:
    """Random access to the examples of prepared crops, with a bounded cache of crops."""

    def __init__(self, files: list[Path], cached: int, depths: set[int] | None = None) -> None:
        """``depths``: the block depths whose examples are drawn (None: all)."""
        self.files, self.cached = files, cached
        self._cache: OrderedDict[int, CropExamples] = OrderedDict()
        rows = []
        for i, f in enumerate(files):
            with np.load(f) as z:
                d = np.asarray(z["depth"])
            keep = np.ones(len(d), bool) if depths is None else np.isin(d, sorted(depths))
            rows += [(i, j) for j in np.flatnonzero(keep)]
        self.index = np.array(rows, np.int64).reshape(-1, 2)

    def crop(self, i: int) -> CropExamples:
        if i in self._cache:
            self._cache.move_to_end(i)
            return self._cache[i]
        ex = CropExamples.load(self.files[i], half=True)
        self._cache[i] = ex
        if len(self._cache) > self.cached:
            self._cache.popitem(last=False)
        return ex

    def batch(self, picks: np.ndarray, inputs: str = "extended") -> dict[str, np.ndarray]:
        """Stacked arrays of examples ``picks`` (rows of ``index``), with the channels of
        input set ``inputs``."""
        parts = [(self.crop(int(i)), int(j)) for i, j in self.index[picks]]
        out = {k: np.stack([getattr(c, k)[j] for c, j in parts])
               for k in ("g", "r", "target", "coverage", "mask", "tiles", "wrap", "reference",
                         "spb")}
        for k in (*HALF, "reference"):
            out[k] = out[k].astype(np.float32)
        out["counts"] = child_counts(out["r"])
        out["g"], out["r"] = select_inputs(out["g"], out["r"], inputs)
        return out


def measure_normalization(store: ExampleStore, inputs: str = "extended") -> Normalization:
    channels = INPUTS[inputs][0]
    total = np.zeros(channels)
    sq = np.zeros(channels)
    n = 0.0
    for i in range(min(NORM_CROPS, len(store.files))):
        ex = store.crop(i)
        g = ex.g[:, :channels].astype(np.float32)
        m = ex.mask[:, None]
        total += (g * m).sum((0, 2, 3))
        sq += (g.astype(np.float64) ** 2 * m).sum((0, 2, 3))
        n += float(m.sum())
    mean = total / max(n, 1.0)
    std = np.sqrt(np.maximum(sq / max(n, 1.0) - mean ** 2, 0.0))
    return Normalization(mean.astype(np.float32), np.where(std > 1e-6, std, 1.0)
                         .astype(np.float32))


def to_tensors(b: dict[str, np.ndarray], device: str) -> dict[str, torch.Tensor]:
    return {k: torch.as_tensor(np.ascontiguousarray(v), device=device) for k, v in b.items()}


def loss_options(cfg: TrainRConfig) -> dict[str, Any]:
    """The loss's keyword options from the manifest (the parent weight of ``score-l2`` and
    ``field-l2``)."""
    return ({"parent_weight": cfg.parent_weight} if cfg.loss in ("field-l2", "score-l2")
            else {})


@dataclass
class TrainResult:
    net: torch.nn.Module
    normalization: Normalization
    steps: int
    seconds: float | None
    """Training time over every run that made these weights (None: resumed from a checkpoint
    that does not record it)."""
    final_loss: float | None
    """The loss of the last step (None: resumed at the last step from a checkpoint without it)."""
    validation_loss: float | None = None
    """The loss on the validation sample of the weights returned (None: no validation split)."""
    best_step: int | None = None
    """The step of the weights returned where ``keep_best`` chose them (None: the last)."""


VALIDATION_EXAMPLES = 32


def validation_batch(files: list[Path], inputs: str, seed: int,
                     depths: set[int] | None = None) -> dict[str, np.ndarray] | None:
    """A fixed sample of the validation split's examples (None without a validation split)."""
    if not files:
        return None
    store = ExampleStore(files, len(files), depths)
    if len(store.index) == 0:
        return None
    rng = np.random.default_rng([seed, 1])
    picks = rng.choice(len(store.index), min(VALIDATION_EXAMPLES, len(store.index)),
                       replace=False)
    return store.batch(np.sort(picks), inputs)


def covered(net: torch.nn.Module, norm: Normalization, x: dict[str, torch.Tensor]
            ) -> torch.Tensor:
    """The network's child values times the children's covered fractions (the GT is 0 below
    the pixel's surface, ``networks.coverage``)."""
    return net(norm.apply(x["g"]), x["r"], x["wrap"], x["coverage"], x["tiles"], x["counts"])


@torch.no_grad()
def validation_loss(net: torch.nn.Module, norm: Normalization, batch: dict[str, np.ndarray],
                    loss_fn: Callable[..., torch.Tensor], device: str,
                    options: dict[str, Any] | None = None) -> float:
    options = options or {}
    net.eval()
    total, n = 0.0, len(batch["wrap"])
    for i in range(0, n, 8):
        x = to_tensors({k: v[i:i + 8] for k, v in batch.items()}, device)
        total += float(loss_fn(covered(net, norm, x), x["target"], x["mask"],
                               x["reference"], None, **options)) * len(x["wrap"])
    net.train()
    return total / max(n, 1)


def train_network(kind: str, files: list[Path], rcfg: RNetworkConfig, cfg: TrainRConfig, *,
                  seed: int, work: Path, device: str = "cpu", inputs: str = "paper",
                  validation: list[Path] | None = None,
                  progress: Callable[..., Any] | None = None,
                  writer_factory: Callable[[Path], Any] | None = None,
                  depths: set[int] | None = None, world: World = SINGLE) -> TrainResult:
    """Train ``kind`` on input set ``inputs`` of the prepared example ``files`` (their
    examples of block ``depths``; None: all); resume from ``work``'s checkpoint. With
    ``validation`` files, the loss on a fixed sample of their examples is logged at every
    checkpoint (``loss/validation``).

    In a data-parallel ``world`` (``distributed.launch``) every process draws the same global
    batch and computes its shard; rank 0 alone validates, logs and checkpoints, and its result
    is the run's. The weights equal a single process's on the same global batch."""
    if world.size > 1:
        if cfg.batch_size < world.size:
            raise ValueError(f"train_r.batch_size {cfg.batch_size} is smaller than the "
                             f"{world.size} data-parallel processes")
    if not world.main:
        validation, progress, writer_factory = None, None, None
    store = ExampleStore(files, cfg.cached_crops, depths)
    if len(store.index) == 0:
        raise ValueError("the train split has no examples")
    torch.manual_seed(seed % 2**63)
    net = make_r_network(rcfg, kind, *INPUTS[inputs]).to(device)
    opt = torch.optim.Adam(net.parameters(), lr=rcfg.learning_rate)
    loss_fn = LOSSES[cfg.loss]
    start, norm, last_loss = 0, None, None
    best: tuple[float, int, dict[str, torch.Tensor]] | None = None  # (loss, step, weights)
    spent: float | None = 0.0  # training seconds of earlier runs (None: unknown)
    found = load_checkpoint(work)
    if found is not None:
        start, state = found
        ck = torch.load(io.BytesIO(state), weights_only=True, map_location=device)
        net.load_state_dict(ck["net"])
        opt.load_state_dict(ck["opt"])
        torch.set_rng_state(ck["torch_rng"])
        norm = Normalization(ck["norm_mean"].numpy(), ck["norm_std"].numpy())
        # Resumed at the last step, no step runs: the loss is the checkpoint's (older
        # checkpoints have none).
        last_loss = float(ck["loss"]) if "loss" in ck else None
        spent = float(ck["seconds"]) if "seconds" in ck else None
        if ck.get("best") is not None:
            best = (float(ck["best_loss"]), int(ck["best_step"]), ck["best"])
    if norm is None:
        norm = measure_normalization(store, inputs)
    model = world.wrap(net)  # after loading: DDP starts from rank 0's (equal) weights
    shard = world.shard(cfg.batch_size)
    writer = writer_factory(work / "tensorboard") if writer_factory else None
    val = validation_batch(validation or [], inputs, seed, depths)
    val_loss: float | None = None
    t0, pixels = time.perf_counter(), 0.0
    bar = progress(total=cfg.steps, desc=kind, initial=start) if progress else None
    for step in range(start, cfg.steps):
        rng = np.random.default_rng([seed, step])
        picks = rng.integers(0, len(store.index), cfg.batch_size)
        b = store.batch(picks, inputs)
        if cfg.augment:
            b = augment(b, rng, cfg.dark_stripes)
        pixels += float(b["mask"].sum())
        x = to_tensors({k: v[shard] for k, v in b.items()}, device)
        net.train()
        with sharded(world):
            weight = (spb_weights(x["spb"], cfg.spb_weight_exponent)
                      if cfg.spb_weight_exponent else None)
            loss = loss_fn(covered(model, norm, x), x["target"], x["mask"], x["reference"],
                           weight, **loss_options(cfg))
        opt.zero_grad(set_to_none=True)
        world.backward(loss)
        if cfg.clip_grad_norm:
            torch.nn.utils.clip_grad_norm_(net.parameters(), cfg.clip_grad_norm)
        opt.step()
        last_loss = world.total(float(loss.detach()))  # every process sees the same value
        if not np.isfinite(last_loss):
            raise FloatingPointError(f"{kind}: loss is {last_loss} at step {step}")
        done = step + 1
        if writer is not None and (done % cfg.log_every == 0 or done == cfg.steps):
            dt = max(time.perf_counter() - t0, 1e-9)
            writer.add_scalar("loss/train", last_loss, done)
            writer.add_scalar("lr", opt.param_groups[0]["lr"], done)
            writer.add_scalar("throughput/pixels_per_s", pixels / dt, done)
        if world.main and (done % cfg.checkpoint_every == 0 or done == cfg.steps):
            if val is not None:
                val_loss = validation_loss(net, norm, val, loss_fn, device, loss_options(cfg))
                if writer is not None:
                    writer.add_scalar("loss/validation", val_loss, done)
                if cfg.keep_best and (best is None or val_loss < best[0]):
                    best = (val_loss, done, {k: v.detach().clone()
                                             for k, v in net.state_dict().items()})
            buf = io.BytesIO()
            torch.save({"net": net.state_dict(), "opt": opt.state_dict(),
                        "torch_rng": torch.get_rng_state(), "loss": last_loss,
                        "seconds": (None if spent is None
                                    else spent + time.perf_counter() - t0),
                        "norm_mean": torch.as_tensor(norm.mean),
                        "norm_std": torch.as_tensor(norm.std), "kind": kind,
                        "inputs": inputs,
                        "config": rcfg.model_dump_json(), "train": cfg.model_dump_json(),
                        "best": None if best is None else best[2],
                        "best_loss": None if best is None else best[0],
                        "best_step": None if best is None else best[1]}, buf)
            save_checkpoint(work, done, buf.getvalue())
        if bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    if writer is not None:
        writer.close()
    seconds = None if spent is None else spent + time.perf_counter() - t0
    if val is not None and val_loss is None:  # resumed at the last step: nothing ran
        val_loss = validation_loss(net, norm, val, loss_fn, device, loss_options(cfg))
    best_step = None
    if cfg.keep_best and best is not None and best[0] < val_loss:
        net.load_state_dict(best[2])
        val_loss, best_step = best[0], best[1]
    return TrainResult(net, norm, cfg.steps, seconds, last_loss, val_loss, best_step)


def tensorboard_writer(path: Path) -> Any:
    """A TensorBoard ``SummaryWriter`` logging to ``path``."""
    from torch.utils.tensorboard import SummaryWriter

    return SummaryWriter(str(path))


def train_network_in(world: World, *args: Any, **kwargs: Any) -> TrainResult:
    """``train_network`` as a process of ``world`` (``distributed.launch``'s entry) on the
    world's device, its network returned on the CPU."""
    result = train_network(*args, **(kwargs | {"world": world, "device": world.device}))
    result.net = result.net.cpu()
    return result
