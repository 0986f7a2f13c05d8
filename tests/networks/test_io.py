"""Weights and metadata round-trip without pickled code (safetensors; torch weights_only)."""

from __future__ import annotations

import json
import pickle

import pytest
import torch

from pipeline.networks import io
from pipeline.networks.rnet import R_KINDS, make_r_network
from tests.networks.helpers import TINY, inputs

META = {"normalization": {"kind": "log1p", "scale": "tile-mean"}, "epoch": 3}


@pytest.mark.parametrize("use_safetensors", [True, False], ids=["safetensors", "torch"])
@pytest.mark.parametrize("kind", R_KINDS)
def test_round_trip_gives_identical_outputs(tmp_path, kind, use_safetensors):
    torch.manual_seed(0)
    net = make_r_network(TINY, kind, 3, 4)
    path = tmp_path / "r.weights"
    io.save_weights(path, net, META, use_safetensors=use_safetensors)
    loaded, meta = io.load_weights(path)
    assert type(loaded) is type(net) and not loaded.training
    assert {k: meta[k] for k in META} == META
    assert meta["network"] == {"kind": kind, "config": TINY.model_dump(mode="json"),
                               "g_channels": 3, "r_channels": 4}
    g, r = inputs(2, 3, 4, 5)
    wrap = torch.tensor([True, False])
    with torch.no_grad():
        assert torch.equal(net.eval()(g, r, wrap), loaded(g, r, wrap))
    assert (tmp_path / "r.weights.json").exists() == (not use_safetensors)


def test_files_load_as_plain_tensors(tmp_path):
    net = make_r_network(TINY, "image-direction", 3, 4)
    io.save_weights(tmp_path / "a", net, {}, use_safetensors=True)
    from safetensors import safe_open
    from safetensors.torch import load_file

    assert set(load_file(str(tmp_path / "a"))) == set(net.state_dict())
    with safe_open(str(tmp_path / "a"), framework="pt") as f:
        assert json.loads(f.metadata()[io.META_KEY])["network"]["kind"] == "image-direction"
    io.save_weights(tmp_path / "b", net, {}, use_safetensors=False)
    state = torch.load(tmp_path / "b", weights_only=True)
    assert set(state) == set(net.state_dict())


class _Payload:
    """Runs code when unpickled: what a weights-only loader must refuse."""

    def __reduce__(self):
        return (print, ("unpickled code ran",))


def test_pickled_code_is_refused(tmp_path):
    path = tmp_path / "evil"
    torch.save({"x": _Payload()}, path)
    (tmp_path / "evil.json").write_text(json.dumps({"network": {}}))
    with pytest.raises(pickle.UnpicklingError):
        io.load_weights(path)


def test_reserved_key_and_foreign_files(tmp_path):
    net = make_r_network(TINY, "direction", 3, 4)
    with pytest.raises(ValueError, match="reserved"):
        io.save_weights(tmp_path / "x", net, {"network": 1})
    from safetensors.torch import save_file

    save_file({"w": torch.zeros(1)}, str(tmp_path / "foreign"))
    with pytest.raises(ValueError, match="metadata"):
        io.load_weights(tmp_path / "foreign")


def test_weights_of_another_form_of_the_network_are_one_clear_error(tmp_path):
    # A checkpoint whose tensors do not fit what its metadata rebuilds (an earlier form of the
    # conserving kernel had 49 logits a pixel): one line naming the file and a tensor.
    from safetensors.torch import load_file, save_file

    from pipeline.errors import InputError

    net = make_r_network(TINY.model_copy(update={"output": "conserving"}), "image", 3, 4)
    path = tmp_path / "r.weights"
    io.save_weights(path, net, META)
    state, meta = load_file(str(path)), io._read(path)[1]
    state["kernel.out.weight"] = torch.zeros(49, *state["kernel.out.weight"].shape[1:])
    save_file(state, str(path), metadata={io.META_KEY: json.dumps(meta)})
    with pytest.raises(InputError, match=r"r\.weights: its weights do not fit.*kernel\.out"):
        io.load_weights(path)
