"""The train_q report: learning curves, ranking, the GT-noise check and Fig. 10 as tables, and
pictures of the partitions (the leaves over a pixel's square). Not part of the task's code
version: editing it retrains nothing."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from pipeline.directions import blocks as B
from pipeline.imaging import LUMINANCE


def _f(x: Any, spec: str = ".3g") -> str:
    return "-" if x is None else format(x, spec)


def learning_curves(out: Path, metrics: dict[str, Any]) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(9, 3.2))
    p = metrics["pretrain"]
    ax[0].plot(p["steps"], p["loss"])
    ax[0].set(xlabel="step", ylabel="loss (encoded Q')", title="pre-training", yscale="log")
    f = metrics["finetune"]
    if f["steps"]:
        loss = np.asarray(f["loss"])
        k = max(1, len(loss) // 50)
        smooth = np.convolve(loss, np.ones(k) / k, mode="valid")
        ax[1].plot(f["steps"][:len(smooth)], smooth)
    ax[1].set(xlabel="action", ylabel="minibatch loss", title="fine-tuning (Algorithm 1)",
              yscale="log")
    fig.tight_layout()
    path = out / "learning_curves.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _draw(ax, st, values: np.ndarray, pixel: int, vmax: float, title: str) -> None:
    from matplotlib.patches import Rectangle

    d, iu, iv = st.hierarchy.leaves
    u0, u1, v0, v1 = B.block_bounds(d, iu, iv)
    import matplotlib

    cmap = matplotlib.colormaps["magma"]
    for k in range(len(d)):
        c = cmap(np.log1p(max(values[pixel, k], 0)) / max(np.log1p(vmax), 1e-30))
        ax.add_patch(Rectangle((v0[k], u0[k]), v1[k] - v0[k], u1[k] - u0[k], facecolor=c,
                               edgecolor="white", linewidth=0.3))
    ax.set(xlim=(0, 1), ylim=(1, 0), xticks=[], yticks=[], title=title)
    ax.set_aspect("equal")


def partition_pictures(out: Path, env, adaptive_state, greedy_state, pixels: int = 3) -> Path:
    """Leaves of Algorithm 2's and the greedy partition over a few pixels' squares (v across,
    u = sin^2 theta down), coloured by the R-network's value, beside the GT field."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from pipeline.adaptive.reconstruct import leaf_values

    st = adaptive_state
    vals = [leaf_values(env.rmodel, env.tiles, [s])[0] @ LUMINANCE
            for s in (st, greedy_state)]
    truth = env.truth[st.tile]
    ok = np.flatnonzero(st.valid)
    chosen = ok[np.linspace(0, len(ok) - 1, pixels).astype(int)]
    fig, ax = plt.subplots(pixels, 3, figsize=(7.5, 2.5 * pixels), squeeze=False)
    for r, p in enumerate(chosen):
        g = truth.m1[truth.depth][p]
        # A robust top of the colour scale: a GT cell of 2 samples can be a firefly.
        vmax = float(max(np.percentile(g, 99), 1e-30))
        ax[r, 0].imshow(np.log1p(np.maximum(g, 0)), cmap="magma", extent=(0, 1, 1, 0),
                        vmin=0, vmax=np.log1p(vmax))
        ax[r, 0].set(xticks=[], yticks=[], title=f"GT, pixel {p}")
        _draw(ax[r, 1], st, vals[0], p, vmax, f"adaptive ({st.hierarchy.n_leaves} leaves)")
        _draw(ax[r, 2], greedy_state, vals[1], p, vmax,
              f"greedy ({greedy_state.hierarchy.n_leaves} leaves)")
    fig.tight_layout()
    path = out / "partitions.png"
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def write_report(out: Path, name: str, metrics: dict[str, Any]) -> None:
    learning_curves(out, metrics)
    lines = [f"# train_q: {name}", "",
             f"{metrics['examples']['train_blocks']} pre-training blocks from "
             f"{metrics['examples']['train_crops']} train crops; "
             f"{metrics['examples']['test_blocks']} held-out blocks from "
             f"{metrics['examples']['test_crops']} test crops. Device: {metrics['device']}; "
             f"{metrics['seconds']:.0f} s in all.", "",
             "![learning curves](learning_curves.png)", "",
             "## Action ranking on held-out states", "",
             "| network | picks the better action | by immediate reward | always refine | "
             "random | network refines | Spearman over a state's actions |",
             "|---|---|---|---|---|---|---|"]
    for label, key in (("pre-trained", "ranking_pretrained"), ("fine-tuned", "ranking")):
        r = metrics[key]
        lines.append(f"| {label} | {_f(r['pick_accuracy'])} | "
                     f"{_f(r['pick_accuracy_immediate_reward'])} | {_f(r['always_refine'])} | "
                     f"0.5 | {_f(r['network_refine_share'])} | {_f(r['spearman_mean'])} |")
    lines += ["", "## Rewards against the GT's noise", "",
              "Share of held-out blocks whose tile reward exceeds twice its GT-noise standard "
              "deviation (``adaptive.truth``), by block depth:", "",
              "| depth | resample | refine |", "|---|---|---|"]
    for d, row in sorted(metrics["ranking"]["reward_above_2_noise_sd_by_depth"].items()):
        lines.append(f"| {d} | {_f(row.get('resample'))} ({row.get('resample_blocks', 0)}) | "
                     f"{_f(row.get('refine'))} ({row.get('refine_blocks', 0)}) |")
    f10 = metrics["fig10"]
    lines += ["", "## Fig. 10: partitions at equal samples (test crops)", "",
              "| partition | samples / pixel | leaves / tile | field error (mean) | (median) | "
              "second moment (mean) | (median) |", "|---|---|---|---|---|---|---|"]
    for n, row in f10["partitions"].items():
        lines.append(f"| {n} | {row['samples_per_pixel']:.0f} | {row['leaves_per_tile']:.0f} | "
                     f"{_f(row['field_error'])} | {_f(row['field_error_median'])} | "
                     f"{_f(row['second_moment'])} | {_f(row['second_moment_median'])} |")
    if f10.get("ratio"):
        lines += ["", f"Adaptive over the best other partition at equal samples "
                  f"({', '.join(f10.get('equal_samples', []))}): field error "
                  f"{_f(f10['ratio']['field_error'])} (best: "
                  f"{f10['best_other']['field_error']}), second moment "
                  f"{_f(f10['ratio']['second_moment'])} (best: "
                  f"{f10['best_other']['second_moment']})."]
    if f10.get("ratio_all"):
        lines += [f"Over every other partition, more samples included: field error "
                  f"{_f(f10['ratio_all']['field_error'])}, second moment "
                  f"{_f(f10['ratio_all']['second_moment'])}."]
    lines += ["",
              "![partitions](partitions.png)", ""]
    (out / "report.md").write_text("\n".join(lines))
