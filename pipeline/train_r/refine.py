"""Training the blend head on a trained, frozen R-network (DESIGN.md section 5).

The second phase of a train_r task, when the manifest asks for it (``blend_steps``): the head of
``networks.blend`` learns, per child, how far to trust the child's own samples over the network's
value. It sees the network's covered values (clamped at 0, as ``evaluate.predict`` gives them)
and the children's encoded statistics with the sample count, whatever the network's input set.
Same loss, spb weights, augmentation and batches drawn per step from (seed, step) as the
network's training (``train``), so a kill resumes it byte for byte from its checkpoint in
``work``.
"""

from __future__ import annotations

import io
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch

from pipeline.manifest.schema import TrainRConfig
from pipeline.networks.blend import BlendHead
from pipeline.networks.inputs import Normalization
from pipeline.runner.checkpoint import load_checkpoint, save_checkpoint
from pipeline.train_r.augment import augment
from pipeline.train_r.examples import select_inputs
from pipeline.train_r.loss import LOSSES, spb_weights
from pipeline.train_r.train import ExampleStore, loss_options, to_tensors


def train_blend(net: torch.nn.Module, norm: Normalization, files: list[Path],
                cfg: TrainRConfig, *, seed: int, work: Path, device: str = "cpu",
                inputs: str = "paper", progress: Callable[..., Any] | None = None,
                desc: str = "blend") -> tuple[BlendHead, float | None]:
    """The blend head trained for ``cfg.blend_steps`` on the prepared ``files`` with ``net``
    frozen, resumed from ``work``'s checkpoint; and its last loss (None: resumed at the end from
    a checkpoint, nothing ran)."""
    store = ExampleStore(files, cfg.cached_crops)
    torch.manual_seed(seed % 2**63)
    head = BlendHead(cfg.blend_hidden, cfg.blend_context).to(device)
    opt = torch.optim.Adam(head.parameters(), lr=cfg.blend_learning_rate)
    loss_fn = LOSSES[cfg.loss]
    start, last = 0, None
    found = load_checkpoint(work)
    if found is not None:
        start, state = found
        ck = torch.load(io.BytesIO(state), weights_only=True, map_location=device)
        head.load_state_dict(ck["head"])
        opt.load_state_dict(ck["opt"])
        last = float(ck["loss"])
    net.eval()
    bar = progress(total=cfg.blend_steps, desc=desc, initial=start) if progress else None
    for step in range(start, cfg.blend_steps):
        rng = np.random.default_rng([seed, step])
        b = store.batch(rng.integers(0, len(store.index), cfg.batch_size), "extended")
        if cfg.augment:
            b = augment(b, rng, cfg.dark_stripes)
        x = to_tensors(b, device)
        g, r = select_inputs(x["g"], x["r"], inputs)
        with torch.no_grad():
            v = net(norm.apply(g), r, x["wrap"], x["coverage"], x["tiles"],
                    x["counts"]).clamp(min=0)
        weight = (spb_weights(x["spb"], cfg.spb_weight_exponent)
                  if cfg.spb_weight_exponent else None)
        loss = loss_fn(head(v, x["r"]), x["target"], x["mask"], x["reference"], weight,
                       **loss_options(cfg))
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        last = float(loss.detach())
        if not np.isfinite(last):
            raise FloatingPointError(f"blend head: loss is {last} at step {step}")
        done = step + 1
        if done % cfg.checkpoint_every == 0 or done == cfg.blend_steps:
            buf = io.BytesIO()
            torch.save({"head": head.state_dict(), "opt": opt.state_dict(), "loss": last}, buf)
            save_checkpoint(work, done, buf.getvalue())
        if bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    return head.eval(), last
