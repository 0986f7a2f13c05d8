"""The groundtruth stage: one task per (scene variant, crop); outputs as ``dataset`` describes.

Per task: load the variant (``scenegen`` outputs), draw the crop position, trace the features,
cut the crop into tiles and build their frames, trace the GT field of every valid pixel, then depth
by depth choose parents (from the previous depth's buffer, never from the GT) and trace the nested
sample buffers of every density the manifest lists, check every value (a NaN or Inf from the
renderer fails the task, nothing is written), and store.

A task's split (train / validation / test, ``groundtruth.splits`` by base scene) is one of its
inputs, not part of the stage's manifest section: moving a base scene to another split reruns only
that scene's tasks, and since seeds come from the task id, they store the same data with a new
label. ``finalize`` writes the dataset card (``card.json``, ``card.md``): the splits, counts, sizes
on disk, rays traced, time, and the GT's error per base scene and per block depth.
"""

from __future__ import annotations

import json
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.imaging import LUMINANCE
from pipeline.manifest import Manifest
from pipeline.manifest.schema import SPLITS, scene_entry_name
from pipeline.runner import Stage, StageOutputs, Task, TaskContext
from pipeline.storage import atomic_write_json, atomic_write_text, write_exr


def _check_finite(name: str, a: np.ndarray, task: str) -> None:
    bad = ~np.isfinite(a)
    if bad.any():
        raise RuntimeError(f"task {task}: the renderer produced {int(bad.sum())} non-finite "
                           f"values in {name}; nothing was written")


def _folder_size(path: Path) -> int:
    return sum(f.stat().st_size for f in path.rglob("*") if f.is_file())


class GroundtruthStage(Stage):
    name = "groundtruth"
    depends_on = ("scenegen",)
    code_packages = ("pipeline.render", "pipeline.directions", "pipeline.storage")

    def section(self, manifest: Manifest) -> dict[str, Any]:
        return {"seed": manifest.seed, "variant": manifest.render.variant,
                "max_depth": manifest.render.max_depth,
                "tile_size": manifest.hierarchy.tile_size,
                "error_depths": error_depths(manifest),
                "groundtruth": manifest.groundtruth.model_dump(mode="json", exclude={"splits"})}

    def tasks(self, manifest: Manifest, upstream: Mapping[str, StageOutputs]) -> list[Task]:
        scenes = upstream["scenegen"]
        out = []
        for tid, folder in sorted(scenes.tasks.items()):
            if tid.endswith(".base"):
                continue
            split = manifest.groundtruth.splits.split_of(base_scene_of(tid))
            out += [Task(f"{tid}.c{k}", {"variant": tid, "crop": k, "split": split},
                         {"scene": folder})
                    for k in range(manifest.groundtruth.crops_per_variant)]
        return out

    def run_task(self, ctx: TaskContext) -> None:
        import zarr
        from zarr.codecs import BloscCodec

        from pipeline.directions.frames import tile_frames
        from pipeline.groundtruth.buffers import choose_parents, trace_buffers
        from pipeline.groundtruth.encoding import encode, pixel_scale
        from pipeline.groundtruth.features import GRADIENT_UNIT, crop_features, image_gradients
        from pipeline.groundtruth.field import (
            gt_error_by_depth,
            irradiance,
            irradiance_stderr,
            trace_fields,
        )
        from pipeline.render.tracer import IncidentRadianceTracer
        from pipeline.render.variant import init_mitsuba

        t0 = time.perf_counter()
        m, gt_cfg, tid = ctx.manifest, ctx.manifest.groundtruth, ctx.task.id
        mi = init_mitsuba(m.render.variant, threads=ctx.threads)
        scene = mi.load_file(str(ctx.task.upstream["scene"] / "scene.xml"))
        width, height = (int(x) for x in scene.sensors()[0].film().size())
        cs_x, cs_y = min(gt_cfg.crop_size, width), min(gt_cfg.crop_size, height)
        rng = ctx.rng("crop")
        x0 = int(rng.integers(0, width - cs_x + 1))
        y0 = int(rng.integers(0, height - cs_y + 1))

        feats = crop_features(mi, scene, x0, y0, cs_x, cs_y, gt_cfg.feature_spp,
                              ctx.rng("features"), ctx.seed32("features"), gt_cfg.max_chain)
        t_feat = time.perf_counter()
        part, tile_normals, tile_valid = tile_frames(feats.layers["normal"], feats.valid,
                                                     m.hierarchy.tile_size)
        flat_valid = feats.valid.ravel()
        vidx = np.flatnonzero(flat_valid)
        pixels = np.stack(np.divmod(vidx, cs_x), -1).astype(np.int32)  # (y, x)
        tile_of_pixel = part.tile_of_pixels().ravel()[vidx].astype(np.int32)
        points = feats.centre.position[vidx]
        normals = feats.centre.normal[vidx]
        frames = tile_normals[tile_of_pixel]

        tracer = IncidentRadianceTracer(scene, max(1, m.render.max_depth - 1),
                                        m.render.rays_per_batch)
        fields = trace_fields(tracer, points, normals, frames, gt_cfg.gt_resolution,
                              gt_cfg.gt_samples_per_cell, ctx.seed32("gt"))
        _check_finite("the GT field", fields.values, tid)
        if fields.stderr is not None:
            _check_finite("the GT field's error estimate", fields.stderr, tid)
        fields2 = None
        if ctx.task.inputs["split"] in gt_cfg.second_gt:
            fields2 = trace_fields(tracer, points, normals, frames, gt_cfg.gt_resolution,
                                   gt_cfg.gt_samples_per_cell, ctx.seed32("gt2"))
            _check_finite("the second GT field", fields2.values, tid)
        t_gt = time.perf_counter()

        buffers = []
        prev = None  # the previous depth's buffer at the largest spb: it chooses the parents
        for depth in gt_cfg.block_depths:  # 1, 2, ..., D (the schema checks)
            parents = choose_parents(prev, tile_of_pixel, part.count, depth,
                                     gt_cfg.parents_per_tile, gt_cfg.parent_uniform_fraction,
                                     ctx.rng("parents", depth))
            levels = trace_buffers(tracer, points, normals, frames, tile_of_pixel, parents,
                                   depth, gt_cfg.samples_per_block, ctx.seed32("buffer", depth))
            for buf in levels:
                _check_finite(f"buffer spb={buf.spb} depth={depth}", buf.mean, tid)
                _check_finite(f"buffer spb={buf.spb} depth={depth} variance", buf.var, tid)
            buffers += levels
            prev = levels[-1]
        t_buf = time.perf_counter()
        for name, layer in feats.layers.items():
            _check_finite(f"feature {name}", layer, tid)

        out = ctx.out_dir
        write_exr(out / "features.exr", feats.layers)
        g = zarr.open_group(str(out / "field.zarr"), mode="w")
        res = gt_cfg.gt_resolution
        half = gt_cfg.store == "log-half"
        comp = BloscCodec(cname="zstd", clevel=3, shuffle="bitshuffle" if half else "shuffle")

        def put(name: str, data: np.ndarray, chunks: tuple[int, ...] | None = None, grp=g):
            arr = grp.create_array(name, shape=data.shape, dtype=data.dtype,
                                   chunks=chunks or data.shape or (1,), compressors=comp)
            if data.size:
                arr[...] = data

        v = len(vidx)
        scale = pixel_scale(fields.values) if v else np.zeros(0, np.float32)
        put("pixels", pixels)
        put("tile_of_pixel", tile_of_pixel)
        put("tile_normals", tile_normals)
        put("tile_valid", tile_valid)
        put("vertex_position", points.astype(np.float32))
        put("vertex_normal", normals.astype(np.float32))
        pix_chunk = (1, res, res)
        put("gt", encode(fields.values, scale, gt_cfg.store), (*pix_chunk, 3))
        put("gt_scale", scale)
        if fields.stderr is not None:
            put("gt_stderr", encode(fields.stderr, scale, gt_cfg.store), pix_chunk)
        put("gt_count", np.full((res, res), gt_cfg.gt_samples_per_cell, np.uint16))
        if fields2 is not None:  # the noise floor of every score: the GT against itself
            scale2 = pixel_scale(fields2.values) if v else np.zeros(0, np.float32)
            put("gt2", encode(fields2.values, scale2, gt_cfg.store), (*pix_chunk, 3))
            put("gt2_scale", scale2)
        bgroup = g.create_group("buffers")
        rays_buffers = 0
        for buf in buffers:
            bg = bgroup.create_group(f"spb{buf.spb}_d{buf.depth}")
            bg.attrs.update({"spb": buf.spb, "depth": buf.depth})
            put("parents", buf.parents, grp=bg)
            put("mean", buf.mean, grp=bg)
            put("var", buf.var, grp=bg)
            put("count", buf.count, grp=bg)
            # The last two G channels: image gradients of the mean radiance over all blocks,
            # per unit of normalized image coordinate like the G-buffer's.
            mean_img = np.zeros(cs_y * cs_x, np.float32)
            if v:
                mean_img[vidx] = buf.mean.mean(axis=(1, 2)) @ LUMINANCE.astype(np.float32)
            grad = np.stack(image_gradients(mean_img.reshape(cs_y, cs_x), width), -1)
            put("radiance_grad", grad.astype(np.float32), grp=bg)
            rays_buffers += buf.rays
        g.attrs.update({"store": gt_cfg.store, "gt_resolution": res,
                        "gt_samples_per_cell": gt_cfg.gt_samples_per_cell,
                        "crop": [x0, y0, cs_x, cs_y], "image": [width, height],
                        "tile_size": m.hierarchy.tile_size, "gradient_unit": GRADIENT_UNIT,
                        "gradient_scale": width})
        e = irradiance(fields.values) @ LUMINANCE if v else np.zeros(0)
        if v and fields.stderr is not None:
            ok = e > 0
            rel = irradiance_stderr(fields.stderr)[ok] / e[ok]
        else:  # no error estimate with one sample per cell
            rel = np.zeros(0)
        by_depth = (gt_error_by_depth(fields.values, fields.stderr, error_depths(m))
                    if fields.stderr is not None else None)
        atomic_write_json(out / "meta.json", {
            "task": tid, "variant": ctx.task.inputs["variant"],
            "base_scene": base_scene_of(ctx.task.inputs["variant"]),
            "split": ctx.task.inputs["split"], "crop": [x0, y0, cs_x, cs_y],
            "image": [width, height], "gradient_scale": width,
            "valid_pixels": int(v), "pixels": int(cs_x * cs_y), "tiles": int(part.count),
            "rays": {"features": int(cs_x * cs_y * gt_cfg.feature_spp), "gt": fields.rays,
                     "gt2": 0 if fields2 is None else fields2.rays,
                     "buffers": rays_buffers},
            "gt_rel_stderr_irradiance": {
                "median": float(np.median(rel)) if rel.size else None,
                "p90": float(np.percentile(rel, 90)) if rel.size else None},
            "gt_rel_stderr_by_depth": by_depth,
            "max_radiance": float(fields.values.max()) if v else 0.0,
            "bytes": _folder_size(out)})
        # Timings are the one thing two runs of a task do not share: kept out of meta.json.
        atomic_write_json(out / "timing.json", {
            "features": t_feat - t0, "gt": t_gt - t_feat, "buffers": t_buf - t_gt,
            "total": time.perf_counter() - t0})

    def finalize(self, manifest: Manifest, outputs: StageOutputs) -> None:
        from pipeline.groundtruth.field import merge_error_by_depth

        metas = [json.loads((f / "meta.json").read_text())
                 | {"seconds": json.loads((f / "timing.json").read_text())}
                 for _, f in sorted(outputs.tasks.items())]
        by_scene: dict[str, list[dict]] = {}
        for meta in metas:
            by_scene.setdefault(meta["base_scene"], []).append(meta)
        splits = manifest.groundtruth.splits
        names = [scene_entry_name(e) for e in manifest.scenegen.scenes]
        by_depth = merge_error_by_depth([m["gt_rel_stderr_by_depth"] for m in metas
                                         if m["gt_rel_stderr_by_depth"]])
        card = {
            "manifest": manifest.name, "tasks": len(metas),
            "valid_pixels": sum(m["valid_pixels"] for m in metas),
            "bytes": sum(m["bytes"] for m in metas),
            "rays": {k: sum(m["rays"][k] for m in metas) for k in ("features", "gt", "buffers")},
            "gt_resolution": manifest.groundtruth.gt_resolution,
            "gt_samples_per_cell": manifest.groundtruth.gt_samples_per_cell,
            "store": manifest.groundtruth.store,
            "splits": {sp: {"base_scenes": [n for n in names if splits.split_of(n) == sp],
                            "tasks": [m["task"] for m in metas if m["split"] == sp],
                            "valid_pixels": sum(m["valid_pixels"] for m in metas
                                                if m["split"] == sp)}
                       for sp in SPLITS},
            "gt_rel_stderr_by_depth": by_depth,
            "scenes": {s: {"split": ms[0]["split"], "crops": len(ms),
                           "valid_pixels": sum(m["valid_pixels"] for m in ms),
                           "median_rel_stderr_irradiance": _median(
                               [m["gt_rel_stderr_irradiance"]["median"] for m in ms])}
                       for s, ms in sorted(by_scene.items())},
        }
        atomic_write_json(outputs.root / "card.json", card)
        atomic_write_text(outputs.root / "card.md", _card_markdown(manifest, card))
        # Seconds differ between two runs of the same manifest: outside the card, so that the
        # card is the same bytes on every executor.
        atomic_write_json(outputs.root / "timing.json", {
            "task_seconds": sum(m["seconds"]["total"] for m in metas),
            "tasks": {m["task"]: m["seconds"] for m in metas}})


def base_scene_of(variant: str) -> str:
    """The base scene name of a scenegen task id (``N.vKKK`` -> ``N``)."""
    return variant.rsplit(".", 1)[0]


def error_depths(manifest: Manifest) -> list[int]:
    """The block depths the GT error is reported at: 1 to 5 or the hierarchy's deepest."""
    return list(range(1, max(5, manifest.hierarchy.max_depth) + 1))


def _pct(x: float | None) -> str:
    return "n/a" if x is None else f"{x:.2%}"


def _card_markdown(manifest: Manifest, card: dict[str, Any]) -> str:
    g = card["gt_resolution"]
    grid_depth = round(np.log(g) / np.log(4))
    lines = [f"# Dataset card: {manifest.name}", "",
             f"- tasks (variant x crop): {card['tasks']}, valid pixels: {card['valid_pixels']}",
             f"- GT: {g}^2 cells per pixel (depth {grid_depth}), "
             f"{card['gt_samples_per_cell']} samples per cell, stored as {card['store']}",
             f"- on disk: {card['bytes'] / 2**20:.1f} MiB "
             f"({card['bytes'] / max(card['tasks'], 1) / 2**20:.2f} MiB per crop)",
             f"- rays traced: {sum(card['rays'].values()):,} "
             f"(features {card['rays']['features']:,}, GT {card['rays']['gt']:,}, "
             f"buffers {card['rays']['buffers']:,})",
             "- task time: timing.json (not part of the card: it differs between runs)", "",
             "## Splits (by base scene; base scenes not listed in the manifest are train)", "",
             "| split | base scenes | crops | valid pixels |", "|---|---|---|---|"]
    for sp, d in card["splits"].items():
        lines.append(f"| {sp} | {', '.join(d['base_scenes']) or '(none)'} | {len(d['tasks'])} "
                     f"| {d['valid_pixels']} |")
    lines += ["", "## GT noise per block depth", "",
              "r = standard error of a block's GT luminance mean / that mean, for every valid "
              "pixel and every block of the depth with a positive GT value (cells' errors are "
              "independent: a block's is sqrt(sum of its cells' squared errors) / cells). "
              "Median and 90th percentile over blocks (from a histogram of r at 20 bins per "
              "decade: within 6 %), and the luminance-weighted mean over blocks, "
              "sum(standard errors) / sum(values). A block finer than a GT cell takes its cell's "
              "value, so its row is the cell's error and counts cells (the error of that "
              "approximation is not included).", "",
              "| depth | blocks (value > 0) | blocks = 0 | median r | luminance-weighted mean r "
              "| p90 r | of |", "|---|---|---|---|---|---|---|"]
    for d, e in card["gt_rel_stderr_by_depth"].items():
        of = "blocks" if e["of_depth"] == int(d) else f"its depth-{e['of_depth']} cell"
        lines.append(f"| {d} | {e['blocks']} | {e['zero_blocks']} | {_pct(e['median'])} | "
                     f"{_pct(e['weighted_mean'])} | {_pct(e['p90'])} | {of} |")
    if not card["gt_rel_stderr_by_depth"]:
        lines += ["", "(No error estimate: one sample per GT cell, or no valid pixel.)"]
    lines += ["", "## Base scenes", "",
              "| base scene | split | crops | valid pixels | "
              "median rel. std. error of GT irradiance |", "|---|---|---|---|---|"]
    for s, d in card["scenes"].items():
        lines.append(f"| {s} | {d['split']} | {d['crops']} | {d['valid_pixels']} | "
                     f"{_pct(d['median_rel_stderr_irradiance'])} |")
    return "\n".join(lines) + "\n"


def _median(xs: list[float | None]) -> float | None:
    vals = [x for x in xs if x is not None]
    return float(np.median(vals)) if vals else None
