"""Benchmark: the ``sdtree`` method's cost and variance per sample against Mitsuba's ``path``.

For each configuration ``ALPHA:DEPTH[:DIRDEPTH[:C]]`` (``ALPHA`` a fixed selection probability or
``learned``; ``DEPTH`` the ``guide_depth``, 0 = every vertex; ``DIRDEPTH`` the directional
quadtrees' deepest level, default 6; ``C`` the spatial split constant, default 4000) an SD-tree is
trained with ``--passes`` doubling passes (as the method trains, without its time budget), then its
final render, one more training pass and ``path`` are timed alternately (medians over
``--repeats``, after a warm-up). The timed renders have independent seeds, so they also give each
estimator's relative variance per sample: the mean over pixels and channels of the between-render
variance / (mean^2 + 0.01), times spp (DESIGN.md section 8's weighting). Efficiency at equal time
is variance x seconds per sample. The guided integrator without a guide is timed too (its own
overhead). Scenes render at their own film size: pass the scene ``eval-scene`` wrote
(``OUT/scene/scene.xml``) for the evaluation's.
"""

from __future__ import annotations

import statistics
import time
from typing import Any, NamedTuple

import numpy as np

from pipeline.errors import InputError
from pipeline.eval.metrics import EPSILON
from pipeline.render.scenes import load_scene
from pipeline.render.variant import init_mitsuba


class Config(NamedTuple):
    """One SD-tree configuration of the bench: ``ALPHA:DEPTH[:DIRDEPTH[:C]]``."""

    alpha: str
    """'learned' or a fixed selection probability in [0, 1)."""
    depth: int
    """``guide_depth``: guided (and recorded) vertices, 0 = every vertex."""
    dir_depth: int = 6
    """``max_dir_depth``: the directional quadtrees' deepest level (grid ``2**dir_depth``)."""
    c: float = 4000.0
    """Mueller's spatial split constant (a leaf splits above ``c * sqrt(2**pass)`` records)."""

    @property
    def key(self) -> str:
        extra = "" if (self.dir_depth, self.c) == (6, 4000.0) else f":{self.dir_depth}:{self.c:g}"
        return f"{self.alpha}:{self.depth}{extra}"


def parse_configs(text: str) -> list[Config]:
    """'learned:3,0.5:0,learned:3:8:1000' -> Configs; one-line errors naming the value."""
    out = []
    for item in (x.strip() for x in text.split(",") if x.strip()):
        parts = item.split(":")
        try:
            if len(parts) > 4:
                raise ValueError
            alpha = parts[0]
            d = int(parts[1]) if len(parts) > 1 and parts[1] else 3
            dd = int(parts[2]) if len(parts) > 2 else 6
            c = float(parts[3]) if len(parts) > 3 else 4000.0
            if alpha != "learned" and not 0.0 <= float(alpha) < 1.0:
                raise ValueError
        except ValueError:
            raise InputError(f"--configs: {item!r} is not ALPHA:DEPTH[:DIRDEPTH[:C]] (ALPHA "
                             "'learned' or in [0, 1), DEPTH >= 0, DIRDEPTH in 1..10, C > 0)"
                             ) from None
        if d < 0:
            raise InputError(f"--configs: {item!r}: DEPTH must be >= 0")
        if not 1 <= dd <= 10:
            raise InputError(f"--configs: {item!r}: DIRDEPTH must be in 1..10")
        if not c > 0.0:
            raise InputError(f"--configs: {item!r}: C must be > 0")
        out.append(Config(alpha, d, dd, c))
    if not out:
        raise InputError("--configs: at least one ALPHA:DEPTH")
    return out


def relative_variance_per_spp(images: list[np.ndarray], spp: int) -> float:
    """Mean over pixels and channels of the between-image variance / (mean^2 + EPSILON), x spp."""
    r = np.stack(images).astype(np.float64)
    m = r.mean(axis=0)
    return float(np.mean(r.var(axis=0, ddof=1) / (m * m + EPSILON)) * spp)


def bench_sdtree(scene_spec: str, configs: list[Config], max_depth: int = 8,
                 spp: int = 64, repeats: int = 8, passes: int = 9,
                 variant: str = "llvm_ad_rgb", seed: int = 0) -> dict[str, Any]:
    mi = init_mitsuba(variant, source="--variant")
    import drjit as dr

    from pipeline.eval.budget import spp_weighted_mean
    from pipeline.eval.sdtree.method import training_pass
    from pipeline.render.guided.integrator import register
    from pipeline.render.guided.sdtree.direction_guide import SDTreeDirectionGuide
    from pipeline.render.guided.sdtree.guide_dr import SDTreeGuideDr
    from pipeline.render.guided.sdtree.tree import SDTree
    from pipeline.seeds import uint32_seed

    if repeats < 2:
        raise InputError(f"--repeats = {repeats}: at least 2 (the variance needs two renders)")
    register()
    scene = load_scene(scene_spec)

    def render(integrator: Any, k: int) -> tuple[float, np.ndarray]:
        t0 = time.perf_counter()
        img = np.array(mi.render(scene, integrator=integrator, spp=spp, seed=k))[..., :3]
        dr.sync_thread()
        return time.perf_counter() - t0, img

    path = mi.load_dict({"type": "path", "max_depth": max_depth})
    bare = mi.load_dict({"type": "guided", "max_depth": max_depth})
    runs: dict[str, dict[str, Any]] = {}
    for cfg in configs:
        alpha = cfg.alpha
        integrator = mi.load_dict({"type": "guided", "max_depth": max_depth})
        integrator.guide_depth = cfg.depth
        learn = alpha == "learned"
        tree = SDTree.from_scene(scene, c=cfg.c, max_dir_depth=cfg.dir_depth,
                                 alpha=0.5 if learn else float(alpha))
        guide, prior = None, []
        for k in range(passes):
            estimate = spp_weighted_mean(prior) if prior else None
            _, img = training_pass(mi, scene, integrator, 1 << k, uint32_seed(seed, "pass", k),
                                   tree, learn_alpha=learn, pixel_estimate=estimate)
            prior.append((1 << k, img))
            tree.refine(k)
            g = SDTreeGuideDr(tree)
            guide = SDTreeDirectionGuide(g, g.alpha if learn else float(alpha))
            integrator.set_guide(guide)
        used = guide.alpha[guide.tree.trained]
        runs[cfg.key] = {"integrator": integrator, "tree": tree, "spatial": guide.tree.spatial,
                         "render_s": [], "train_s": [], "images": [], "leaves": tree.n_leaves,
                         "alpha_mean": used.mean(axis=0).round(3).tolist()
                         if used.size else None}
    # Warm-up (kernel compilation), then every side in turn per repetition.
    render(path, 10_000)
    render(bare, 10_000)
    for r in runs.values():
        render(r["integrator"], 10_000)
        training_pass(mi, scene, r["integrator"], spp, 10_000, r["tree"], spatial=r["spatial"])
    t_path, t_bare, path_images = [], [], []
    for k in range(repeats):
        t, img = render(path, k)
        t_path.append(t)
        path_images.append(img)
        t_bare.append(render(bare, k)[0])
        for r in runs.values():
            t, img = render(r["integrator"], k)
            r["render_s"].append(t)
            r["images"].append(img)
            t0 = time.perf_counter()
            training_pass(mi, scene, r["integrator"], spp, 20_000 + k, r["tree"],
                          spatial=r["spatial"])
            r["train_s"].append(time.perf_counter() - t0)
    p = statistics.median(t_path) / spp
    v_path = relative_variance_per_spp(path_images, spp)
    out = {}
    for name, r in runs.items():
        s = statistics.median(r["render_s"]) / spp
        v = relative_variance_per_spp(r["images"], spp)
        out[name] = {"leaves": r["leaves"], "alpha_mean": r["alpha_mean"],
                     "render_ratio": s / p,
                     "train_ratio": statistics.median(r["train_s"]) / spp / p,
                     "relvar_per_spp": v, "relvar_ratio": v / v_path,
                     "efficiency_ratio": (v * s) / (v_path * p)}
    return {"bench": "sdtree", "scene": scene_spec, "variant": variant, "max_depth": max_depth,
            "spp": spp, "repeats": repeats, "passes": passes, "threads": dr.thread_count(),
            "path_s_per_spp": p, "path_relvar_per_spp": v_path,
            "no_guide_ratio": statistics.median(t_bare) / spp / p, "configs": out}
