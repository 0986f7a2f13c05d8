"""Save and load R-network weights in formats that load without running code (DESIGN.md 5).

Weights go to a safetensors file, with the metadata as JSON in its header (key ``irfield``), when
the ``safetensors`` package is importable; otherwise to ``torch.save(state_dict)``, read back with
``torch.load(weights_only=True)`` (which refuses pickled code), and the metadata to a sibling JSON
file (``<path>.json``). ``load_weights`` tells the two apart by the file's first bytes, so either
loads wherever the package is present.

The stored metadata is the caller's dict (normalization, training provenance, ...) plus the key
``network``: kind, ``RNetworkConfig`` and input widths, from which ``load_weights`` rebuilds the
network before loading the weights. A blend head (``networks.blend``) travels in the same file:
its tensors under the ``blend.`` prefix and its settings in the metadata's ``blend`` (None: none);
``load_blend`` rebuilds it.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import torch

from pipeline.errors import InputError
from pipeline.manifest.schema import RNetworkConfig
from pipeline.networks.blend import BlendHead
from pipeline.networks.rnet import RNetwork, make_r_network

try:
    import safetensors.torch as _st
except ImportError:  # pragma: no cover - safetensors is a dependency; this is the fallback
    _st = None

META_KEY = "irfield"
NETWORK_KEY = "network"
BLEND_KEY = "blend"
BLEND_PREFIX = "blend."
_ZIP_MAGIC = b"PK\x03\x04"  # torch.save's zip format


def _sidecar(path: Path) -> Path:
    return path.with_name(path.name + ".json")


def network_meta(net: RNetwork) -> dict[str, Any]:
    """What rebuilds ``net``: kind, config, input widths (JSON-serializable)."""
    return {"kind": net.kind, "config": net.cfg.model_dump(mode="json"),
            "g_channels": net.g_channels, "r_channels": net.r_channels}


def save_weights(path: str | Path, net: RNetwork, meta: dict[str, Any],
                 use_safetensors: bool | None = None, blend: BlendHead | None = None) -> None:
    """Write ``net``'s weights, ``blend``'s (if any) and ``meta`` (JSON-serializable) to
    ``path``.

    ``use_safetensors``: None uses it where importable; False forces the torch fallback.
    """
    for key in (NETWORK_KEY, BLEND_KEY):
        if key in meta:
            raise ValueError(f"meta key {key!r} is reserved (written by save_weights)")
    path = Path(path)
    full = {**meta, NETWORK_KEY: network_meta(net),
            BLEND_KEY: None if blend is None else {"hidden": blend.hidden,
                                                   "context": blend.context}}
    text = json.dumps(full, sort_keys=True)
    state = {k: v.detach().to("cpu").contiguous() for k, v in net.state_dict().items()}
    if blend is not None:
        state.update({BLEND_PREFIX + k: v.detach().to("cpu").contiguous()
                      for k, v in blend.state_dict().items()})
    use = _st is not None if use_safetensors is None else use_safetensors
    if use:
        if _st is None:
            raise RuntimeError("safetensors is not installed")
        _st.save_file(state, str(path), metadata={META_KEY: text})
        _sidecar(path).unlink(missing_ok=True)  # a stale fallback sidecar would mislead
    else:
        torch.save(state, path)
        _sidecar(path).write_text(text + "\n")


def _read(path: Path) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    with path.open("rb") as f:
        head = f.read(4)
    if head == _ZIP_MAGIC:
        state = torch.load(path, map_location="cpu", weights_only=True)
        return state, json.loads(_sidecar(path).read_text())
    if _st is None:
        raise RuntimeError(f"{path} is a safetensors file and safetensors is not installed")
    from safetensors import safe_open

    with safe_open(str(path), framework="pt") as f:
        header = f.metadata() or {}
    if META_KEY not in header:
        raise ValueError(f"{path}: no {META_KEY!r} metadata (not written by save_weights)")
    return _st.load_file(str(path)), json.loads(header[META_KEY])


def network_from_meta(spec: dict[str, Any]) -> RNetwork:
    """A freshly initialized network of the kind, config and input widths that ``spec`` (the
    metadata's ``network`` entry, ``network_meta``) describes; seed torch's generator first."""
    # Checkpoints from before the conserving output gave the child values directly.
    cfg = RNetworkConfig(**{"output": "direct", **spec["config"]})
    return make_r_network(cfg, spec["kind"], int(spec["g_channels"]), int(spec["r_channels"]))


def load_weights(path: str | Path,
                 device: torch.device | str = "cpu") -> tuple[RNetwork, dict[str, Any]]:
    """The network saved at ``path`` (rebuilt from its metadata, weights loaded, eval mode, on
    ``device``) and the stored metadata (the caller's dict plus ``network``)."""
    state, meta = _read(Path(path))
    spec = meta[NETWORK_KEY]
    net = network_from_meta(spec)
    try:
        net.load_state_dict({k: v for k, v in state.items() if not k.startswith(BLEND_PREFIX)},
                            strict=True)
    except RuntimeError as e:  # torch's message lists every tensor: keep the first one
        lines = [ln.strip() for ln in str(e).splitlines() if ln.strip()]
        raise InputError(f"{path}: its weights do not fit the {spec['kind']} network its "
                         f"metadata describes (an earlier form of the network?): "
                         f"{lines[1] if len(lines) > 1 else lines[0]}") from None
    return net.to(device).eval(), meta


def load_blend(path: str | Path, device: torch.device | str = "cpu") -> BlendHead | None:
    """The blend head saved with the weights at ``path`` (eval mode, on ``device``), or None
    where the checkpoint has none."""
    state, meta = _read(Path(path))
    spec = meta.get(BLEND_KEY)
    if spec is None:
        return None
    head = BlendHead(int(spec["hidden"]), bool(spec.get("context", False)))
    head.load_state_dict({k[len(BLEND_PREFIX):]: v for k, v in state.items()
                          if k.startswith(BLEND_PREFIX)}, strict=True)
    return head.to(device).eval()
