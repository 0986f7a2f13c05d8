"""The learned method's checkpoint: an R-network, a Q-network and the settings they were trained
under, in one folder with a model card (DESIGN.md sections 5-7).

A checkpoint folder holds ``q.safetensors`` (the Q-network, its metadata naming the limits and
the stop rule), ``r/weights.safetensors`` (the R-network), ``card.json`` (what a render needs:
the tile size and the feature samples of the G maps; and what a reader needs: the data, the
steps, the validation and test numbers, the command) and ``MODEL_CARD.md``. ``ship`` makes one
from a pipeline run (``python -m pipeline ship-checkpoint``); the project ships one trained by
a CPU manifest (its card names which) in ``pipeline/models/cpu``, the default of every learned
method.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pipeline.errors import InputError

SHIPPED = Path(__file__).resolve().parent.parent / "models" / "cpu"
"""The checkpoint the project ships (its ``MODEL_CARD.md`` names the manifest)."""
Q_FILE = "q.safetensors"
R_FOLDER = "r"
CARD = "card.json"


@dataclass
class LearnedCheckpoint:
    """A loaded checkpoint: the networks and the settings a render needs."""

    folder: Path
    qmodel: Any
    """``adaptive.algorithm2.QModel``."""
    rmodel: Any
    """``adaptive.reconstruct.RModel``."""
    limits: Any
    """``adaptive.state.Limits``."""
    stop_fraction: float
    initial_depth: int
    tile: int
    feature_spp: int
    max_chain: int
    actions_per_step: int
    """Algorithm 2's actions per tile per step (``algorithm2.adaptive_sampling``)."""
    block_stop: float
    """Algorithm 2's per-block stop share of the pixel's irradiance (0: none)."""
    card: dict[str, Any] = field(default_factory=dict)

    @property
    def seconds_per_pixel(self) -> float:
        """The learned method's measured preprocessing (Algorithm 2, the selection
        probability, the gate) per film pixel on the machine of the card: a first guess of its
        time before it has run on a scene."""
        return float(self.card.get("seconds_per_pixel", 8e-3))

    def predicted_seconds(self, pixels: int, uniform_spb: int | None = None) -> float:
        """The learned field's time on a film of ``pixels``: the card's measured curve
        (``bench learned-cost``, seconds a megapixel against film pixels, interpolated in log
        pixels and held at its ends) where it has one, else ``seconds_per_pixel``. With
        ``uniform_spb`` (``ours-r-only``'s field: uniform blocks, no Q-network) the card's
        uniform curve where it has one, scaled up by ``uniform_spb`` over its samples a block
        where more (the tracing, most of it, grows with them; fewer are not scaled down)."""
        import numpy as np

        curve = self.card.get("cost_curve") or {}
        scale = 1.0
        uniform = self.card.get("cost_curve_uniform")
        if uniform_spb is not None and uniform:
            curve = uniform
            scale = max(1.0, int(uniform_spb) / max(int(uniform.get("uniform_spb") or 1), 1))
        pts = sorted((float(p["pixels"]), float(p["s_per_mp"])) for p in curve.get("points", []))
        if not pts:
            return self.seconds_per_pixel * pixels
        x, y = np.log([p for p, _ in pts]), np.array([s for _, s in pts])
        return scale * float(np.interp(np.log(max(pixels, 1)), x, y)) * pixels / 1e6


@contextmanager
def _readable(path: Path) -> Iterator[None]:
    """A file of the checkpoint that cannot be parsed (truncated, overwritten, of another
    version) is an input error naming it, not a traceback from the parser."""
    from safetensors import SafetensorError

    try:
        yield
    except InputError:
        raise
    except (OSError, ValueError, KeyError, TypeError, RuntimeError, SafetensorError) as e:
        first = (str(e).strip().splitlines() or [""])[0][:200]
        raise InputError(f"{path}: unreadable ({type(e).__name__}: {first}); ship the "
                         "checkpoint again (python -m pipeline ship-checkpoint)") from None


def load_checkpoint(folder: str | Path | None = None, device: str = "cpu") -> LearnedCheckpoint:
    """The checkpoint in ``folder`` (None: the shipped one); InputError naming what is missing."""
    from pipeline.adaptive.algorithm2 import QModel
    from pipeline.adaptive.reconstruct import RModel
    from pipeline.adaptive.state import Limits
    from pipeline.manifest.schema import TrainQConfig
    from pipeline.networks.inputs import Normalization
    from pipeline.networks.qnet import load_q

    folder = SHIPPED if folder is None else Path(folder)
    for need in (Q_FILE, CARD, f"{R_FOLDER}/weights.safetensors"):
        if not (folder / need).is_file():
            raise InputError(f"{folder}: no {need} (expected a checkpoint folder, "
                             f"python -m pipeline ship-checkpoint)")
    with _readable(folder / CARD):
        card = json.loads((folder / CARD).read_text())
        render = (int(card["tile_size"]), int(card["feature_spp"]), int(card.get("max_chain", 8)))
    with _readable(folder / Q_FILE):
        qnet, qmeta = load_q(folder / Q_FILE, device)
        lim = qmeta["limits"]
        qmodel = QModel(qnet, Normalization.from_json(qmeta["normalization"]), device)
        max_depth, max_spb, max_actions = (int(lim[k]) for k in ("max_depth", "max_spb",
                                                                  "max_actions"))
        stop, initial = float(qmeta["stop_fraction"]), int(qmeta.get("initial_depth", 1))
        # Checkpoints from before these were stored get the defaults of TrainQConfig.
        fields = TrainQConfig.model_fields
        per_step = int(qmeta.get("actions_per_step", fields["actions_per_step"].default))
        block_stop = float(qmeta.get("block_stop", fields["block_stop"].default))
    with _readable(folder / R_FOLDER / "weights.safetensors"):
        rmodel = RModel.load(folder / R_FOLDER, device)
    # The R-network reconstructs only the depths it was trained on (its GT was dense enough).
    if rmodel.meta.get("depths"):
        max_depth = min(max_depth, max(int(d) for d in rmodel.meta["depths"]))
    return LearnedCheckpoint(folder, qmodel, rmodel, Limits(max_depth, max_spb, max_actions),
                             stop, initial, *render, per_step, block_stop, card)


def _task(run: Path, stage: str, name: str) -> Path:
    index = run / stage / "index.json"
    if not index.is_file():
        raise InputError(f"{run}: no {stage}/index.json (run the {stage} stage first)")
    tasks = json.loads(index.read_text())["tasks"]
    if name not in tasks:
        raise InputError(f"{index}: no task {name!r}")
    return index.parent / tasks[name]


def _last(xs: Any) -> Any:
    return xs[-1] if isinstance(xs, list) and xs else xs


def _fig7(rm: dict[str, Any]) -> dict[str, Any]:
    """The R-network's Fig. 7 table on the test split (train_r's metrics.json)."""
    return {k: rm.get(k) for k in ("rows", "image", "ratio", "black_ratio", "image_ratio",
                                   "depths")}


def _parameters(path: Path) -> int:
    from safetensors import safe_open

    with safe_open(str(path), framework="pt") as f:
        return int(sum(f.get_tensor(k).numel() for k in f.keys()))


def cost_curve(bench: str | Path) -> dict[str, Any]:
    """The card's ``cost_curve`` from a ``bench learned-cost --json`` result file."""
    bench = Path(bench)
    try:
        doc = json.loads(bench.read_text())
        points = [{"pixels": int(r["pixels"]), "s_per_mp": float(r["s_per_mp"]),
                   "rays_per_px": float(r["rays_per_px"])} for r in doc["widths"]]
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise InputError(f"{bench}: not a 'bench learned-cost --json' result ({e})") from None
    if not points:
        raise InputError(f"{bench}: no widths")
    return {"scene": doc.get("scene"), "threads": doc.get("threads"),
            "uniform_spb": doc.get("uniform_spb"), "points": points}


def set_cost_curves(card: dict[str, Any], cost: str | Path | None = None,
                    cost_uniform: str | Path | None = None) -> dict[str, Any]:
    """``card`` with the curve of ``cost`` (Algorithm 2's field) and of ``cost_uniform`` (a
    ``bench learned-cost --uniform-spb`` result: ``ours-r-only``'s field) where given."""
    card = dict(card)
    if cost is not None:
        curve = cost_curve(cost)
        if curve["uniform_spb"] is not None:
            raise InputError(f"{cost}: times uniform blocks (--uniform-spb), not Algorithm 2: "
                             "give it as the uniform curve")
        card["cost_curve"] = curve
    if cost_uniform is not None:
        curve = cost_curve(cost_uniform)
        if curve["uniform_spb"] is None:
            raise InputError(f"{cost_uniform}: times Algorithm 2, not uniform blocks: run "
                             "bench learned-cost with --uniform-spb")
        card["cost_curve_uniform"] = curve
    return card


def update_cost_curves(folder: str | Path, command: str, cost: str | Path | None = None,
                       cost_uniform: str | Path | None = None) -> dict[str, Any]:
    """Put new measured cost curves on the card of the checkpoint in ``folder`` (card.json and
    MODEL_CARD.md rewritten, atomically; the networks untouched). Returns the card."""
    from pipeline.storage.atomic import atomic_write_text

    folder = Path(folder)
    path = folder / CARD
    with _readable(path):
        card = json.loads(path.read_text())
    card = set_cost_curves(card, cost, cost_uniform)
    card["cost_command"] = command
    atomic_write_text(path, json.dumps(card, indent=1, sort_keys=True) + "\n")
    atomic_write_text(folder / "MODEL_CARD.md", card_markdown(card))
    return card


def ship(run: str | Path, out: str | Path, command: str,
         seconds_per_pixel: float | None = None, cost: str | Path | None = None,
         cost_uniform: str | Path | None = None) -> dict[str, Any]:
    """Copy the R- and Q-network of pipeline run ``run`` into checkpoint folder ``out`` with
    its model card; ``cost``: a ``bench learned-cost --json`` result whose curve the card
    keeps (the evaluation's prediction of the field's time). Returns the card."""
    import shutil

    import yaml

    from pipeline.storage.atomic import atomic_write_text

    run, out = Path(run), Path(out)
    resolved = run / "manifest.resolved.yaml"
    if not resolved.is_file():
        raise InputError(f"{run}: no manifest.resolved.yaml (not a pipeline run folder)")
    manifest = yaml.safe_load(resolved.read_text())
    q_task = _task(run, "train_q", "q")
    q_inputs = json.loads((q_task / "task.json").read_text())["inputs"]
    r_task = _task(run, "train_r", q_inputs["r_network"])
    r_inputs = json.loads((r_task / "task.json").read_text()).get("inputs", {})
    qm = json.loads((q_task / "metrics.json").read_text())
    rm = json.loads((r_task / "metrics.json").read_text())
    (out / R_FOLDER).mkdir(parents=True, exist_ok=True)
    shutil.copyfile(q_task / Q_FILE, out / Q_FILE)
    shutil.copyfile(r_task / "weights.safetensors", out / R_FOLDER / "weights.safetensors")
    # The settings it was trained under, for bench reconstruct and bench adaptive.
    shutil.copyfile(resolved, out / "manifest.resolved.yaml")
    files = [out / Q_FILE, out / R_FOLDER / "weights.safetensors"]
    gt = manifest["groundtruth"]
    fig10 = qm.get("fig10", {}).get("partitions", {})
    card = {
        "trained_on": {"manifest": manifest.get("name"),
                       "manifest_sha256": hashlib.sha256(resolved.read_bytes()).hexdigest()[:16],
                       "r_task": r_task.name, "q_task": q_task.name,
                       "r_crops": {k: len(r_inputs.get(k, [])) or rm.get(f"{k}_crops")
                                   for k in ("train", "validation", "test")},
                       "q_crops": {"train": len(q_inputs["train"]),
                                   "test": len(q_inputs["test"])},
                       "base_scenes": sorted({s["base"] for s in manifest["scenegen"]["scenes"]})},
        "size": {"bytes": int(sum(f.stat().st_size for f in files)),
                 "r_parameters": _parameters(files[1]), "q_parameters": _parameters(files[0])},
        "steps": {"r_adam_steps": rm.get("steps"),
                  "q_pretrain_steps": _last(qm.get("pretrain", {}).get("steps")),
                  "q_finetune": {k: v for k, v in qm.get("finetune", {}).items()
                                 if not isinstance(v, list)}},
        "validation": {"r_validation_loss": rm.get("validation_loss")},
        "test": {"r_fig7": _fig7(rm),
                 "q_fig10": {k: {"field_error": v.get("field_error"),
                                 "second_moment": v.get("second_moment"),
                                 "samples_per_pixel": v.get("samples_per_pixel")}
                             for k, v in fig10.items()},
                 "q_ranking": qm.get("ranking")},
        "tile_size": int(manifest["hierarchy"]["tile_size"]),
        "feature_spp": int(gt["feature_spp"]),
        "max_chain": int(gt.get("max_chain", 8)),
        "max_depth": int(manifest["render"]["max_depth"]),
        "command": command,
    }
    if seconds_per_pixel is not None:
        card["seconds_per_pixel"] = float(seconds_per_pixel)
    card = set_cost_curves(card, cost, cost_uniform)
    atomic_write_text(out / CARD, json.dumps(card, indent=1, sort_keys=True) + "\n")
    atomic_write_text(out / "MODEL_CARD.md", card_markdown(card))
    return card


def _g(x: float | None) -> str:
    return "-" if x is None else f"{x:.3g}"


def _curve_table(curve: dict[str, Any]) -> list[str]:
    """The markdown table of a card's cost curve, with a blank line before and after."""
    return ["", "| film pixels | s / MP | rays / px |", "|---|---|---|",
            *(f"| {p['pixels']} | {p['s_per_mp']:.0f} | {p['rays_per_px']:.0f} |"
              for p in curve["points"]), ""]


def card_markdown(card: dict[str, Any]) -> str:
    """The model card as Markdown."""
    t, s, st = card["trained_on"], card["size"], card["steps"]
    lines = [f"# Learned path guiding checkpoint ({t['manifest']})", "",
             "An R-network (image-direction CNN, paper section 5) and a Q-network (section 6), "
             "trained by this pipeline.", "",
             f"- Made by: `{card['command']}`",
             f"- Manifest: `{t['manifest']}`, sha256 of its resolved form `{t['manifest_sha256']}`",
             f"- Tasks: train_r `{t['r_task']}`, train_q `{t['q_task']}`",
             f"- Base scenes: {', '.join(t['base_scenes'])}",
             f"- R-network crops: {t['r_crops']}; Q-network crops: {t['q_crops']}",
             f"- Size: {s['bytes'] / 1e6:.2f} MB; {s['r_parameters']:,} R-network and "
             f"{s['q_parameters']:,} Q-network parameters",
             f"- Steps: {st['r_adam_steps']} Adam steps (R); {st['q_pretrain_steps']} "
             f"pre-training steps and {st['q_finetune'].get('episodes')} episodes "
             f"({st['q_finetune'].get('actions')} actions) of deep Q-learning (Q)",
             f"- Render settings: tiles of {card['tile_size']} px, {card['feature_spp']} feature "
             f"samples a pixel, trained at path depth {card['max_depth']}", "",
             "## Validation and test", "",
             f"- R-network validation loss: {card['validation']['r_validation_loss']}", ""]
    f7 = card["test"].get("r_fig7") or {}
    if f7.get("rows"):
        lines += ["R-network, test split: the block error with the GT's noise subtracted, "
                  "beside the raw sample means, the all-black field and a second GT (the noise "
                  "floor), and the energy kept (train_r/evaluate.py). Worst network/raw "
                  f"{_g(f7.get('ratio'))}, network/black {_g(f7.get('black_ratio'))}, image "
                  f"network/raw at 64 spp {_g(f7.get('image_ratio'))}.", "",
                  "| spb | depth | network | raw | black | noise floor | energy mean | "
                  "energy median |", "|---|---|---|---|---|---|---|---|"]
        lines += [f"| {e['spb']} | {e['depth']} | {_g(e['network'])} | {_g(e['raw'])} | "
                  f"{_g(e['black'])} | {_g(e['noise_floor'])} | {_g(e['energy_mean'])} | "
                  f"{_g(e['energy_median'])} |" for e in f7["rows"]]
        lines += ["", "| spp | network | raw | black | noise floor |", "|---|---|---|---|---|"]
        lines += [f"| {e['spp']} | {_g(e['network'])} | {_g(e['raw'])} | {_g(e['black'])} | "
                  f"{_g(e['noise_floor'])} |" for e in f7.get("image") or []]
        lines.append("")
    fig = card["test"].get("q_fig10") or {}
    if fig:
        lines += ["Q-network, test split, Fig. 10 partitions (lower is better):", "",
                  "| partition | samples / pixel | field error | second moment |",
                  "|---|---|---|---|"]
        lines += [f"| {k} | {v['samples_per_pixel']:.0f} | {v['field_error']:.3g} | "
                  f"{v['second_moment']:.3g} |" for k, v in fig.items()]
        lines.append("")
    rank = card["test"].get("q_ranking")
    if rank:
        lines += [f"Q-network held-out action ranking: {json.dumps(rank)}", ""]
    if "seconds_per_pixel" in card:
        lines += [f"Preprocessing of `ours` (Algorithm 2, the selection probability, the gate) "
                  f"measured when shipped: {card['seconds_per_pixel'] * 1e6:.0f} s per megapixel"
                  " of film (the median of torus, veach-lamp and living-room at 40-48 px wide, "
                  "2-core CPU; each scene then uses its own measured figure).", ""]
    curve = card.get("cost_curve")
    if curve:
        lines += [f"The learned field's cost measured by `bench learned-cost` on "
                  f"`{curve.get('scene')}` ({curve.get('threads')} threads), what the "
                  "evaluation predicts it from:", *_curve_table(curve)]
    uniform = card.get("cost_curve_uniform")
    if uniform:
        lines += [f"`ours-r-only`'s field (uniform depth-1 blocks of {uniform['uniform_spb']} "
                  f"samples, no Q-network) measured the same way on `{uniform.get('scene')}`:",
                  *_curve_table(uniform)]
    if card.get("cost_command"):
        lines += [f"Cost curves last set by `{card['cost_command']}`.", ""]
    return "\n".join(lines)
