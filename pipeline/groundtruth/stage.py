"""The groundtruth stage: one task per (scene variant, crop); outputs as ``dataset`` describes.

Per task: load the variant (``scenegen`` outputs), draw the crop position, trace the features,
cut the crop into tiles and build their frames, trace the GT field of every valid pixel, choose
parents and trace every sparse sample buffer the manifest lists, check every value (a NaN or Inf
from the renderer fails the task, nothing is written), and store. ``finalize`` writes the dataset
card (``card.json``, ``card.md``): counts, sizes on disk, rays traced, time, GT error per scene.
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
                "groundtruth": manifest.groundtruth.model_dump(mode="json")}

    def tasks(self, manifest: Manifest, upstream: Mapping[str, StageOutputs]) -> list[Task]:
        scenes = upstream["scenegen"]
        out = []
        for tid, folder in sorted(scenes.tasks.items()):
            if tid.endswith(".base"):
                continue
            out += [Task(f"{tid}.c{k}", {"variant": tid, "crop": k}, {"scene": folder})
                    for k in range(manifest.groundtruth.crops_per_variant)]
        return out

    def run_task(self, ctx: TaskContext) -> None:
        import zarr
        from zarr.codecs import BloscCodec

        from pipeline.directions.frames import tile_frames
        from pipeline.groundtruth.buffers import choose_parents, trace_buffer
        from pipeline.groundtruth.encoding import encode, pixel_scale
        from pipeline.groundtruth.features import crop_features
        from pipeline.groundtruth.field import irradiance, irradiance_stderr, trace_fields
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
        t_gt = time.perf_counter()

        buffers = []
        for depth in gt_cfg.block_depths:
            parents = choose_parents(fields.values, tile_of_pixel, part.count, depth,
                                     gt_cfg.parents_per_tile, gt_cfg.parent_uniform_fraction,
                                     ctx.rng("parents", depth))
            for spb in gt_cfg.samples_per_block:
                buf = trace_buffer(tracer, points, normals, frames, tile_of_pixel, parents, depth,
                                   spb, ctx.seed32("buffer", spb, depth))
                _check_finite(f"buffer spb={spb} depth={depth}", buf.mean, tid)
                _check_finite(f"buffer spb={spb} depth={depth} variance", buf.var, tid)
                buffers.append(buf)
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
        bgroup = g.create_group("buffers")
        rays_buffers = 0
        for buf in buffers:
            bg = bgroup.create_group(f"spb{buf.spb}_d{buf.depth}")
            bg.attrs.update({"spb": buf.spb, "depth": buf.depth})
            put("parents", buf.parents, grp=bg)
            put("mean", buf.mean, grp=bg)
            put("var", buf.var, grp=bg)
            # The last two G channels: image gradients of the mean radiance over all blocks.
            mean_img = np.zeros(cs_y * cs_x, np.float32)
            if v:
                mean_img[vidx] = buf.mean.mean(axis=(1, 2)) @ LUMINANCE.astype(np.float32)
            img = mean_img.reshape(cs_y, cs_x)
            grad = (np.stack(np.gradient(img)[::-1], -1) if min(cs_x, cs_y) > 1
                    else np.zeros((cs_y, cs_x, 2), np.float32))
            put("radiance_grad", grad.astype(np.float32), grp=bg)
            rays_buffers += buf.rays
        g.attrs.update({"store": gt_cfg.store, "gt_resolution": res,
                        "gt_samples_per_cell": gt_cfg.gt_samples_per_cell,
                        "crop": [x0, y0, cs_x, cs_y], "image": [width, height],
                        "tile_size": m.hierarchy.tile_size})
        e = irradiance(fields.values) @ LUMINANCE if v else np.zeros(0)
        if v and fields.stderr is not None:
            ok = e > 0
            rel = irradiance_stderr(fields.stderr)[ok] / e[ok]
        else:  # no error estimate with one sample per cell
            rel = np.zeros(0)
        atomic_write_json(out / "meta.json", {
            "task": tid, "variant": ctx.task.inputs["variant"], "crop": [x0, y0, cs_x, cs_y],
            "valid_pixels": int(v), "pixels": int(cs_x * cs_y), "tiles": int(part.count),
            "rays": {"features": int(cs_x * cs_y * gt_cfg.feature_spp), "gt": fields.rays,
                     "buffers": rays_buffers},
            "gt_rel_stderr_irradiance": {
                "median": float(np.median(rel)) if rel.size else None,
                "p90": float(np.percentile(rel, 90)) if rel.size else None},
            "max_radiance": float(fields.values.max()) if v else 0.0,
            "bytes": _folder_size(out)})
        # Timings are the one thing two runs of a task do not share: kept out of meta.json.
        atomic_write_json(out / "timing.json", {
            "features": t_feat - t0, "gt": t_gt - t_feat, "buffers": t_buf - t_gt,
            "total": time.perf_counter() - t0})

    def finalize(self, manifest: Manifest, outputs: StageOutputs) -> None:
        metas = [json.loads((f / "meta.json").read_text())
                 | {"seconds": json.loads((f / "timing.json").read_text())}
                 for _, f in sorted(outputs.tasks.items())]
        by_scene: dict[str, list[dict]] = {}
        for meta in metas:
            by_scene.setdefault(meta["variant"].rsplit(".", 1)[0], []).append(meta)
        card = {
            "manifest": manifest.name, "tasks": len(metas),
            "valid_pixels": sum(m["valid_pixels"] for m in metas),
            "bytes": sum(m["bytes"] for m in metas),
            "rays": {k: sum(m["rays"][k] for m in metas) for k in ("features", "gt", "buffers")},
            "task_seconds": sum(m["seconds"]["total"] for m in metas),
            "gt_resolution": manifest.groundtruth.gt_resolution,
            "store": manifest.groundtruth.store,
            "scenes": {s: {"crops": len(ms), "valid_pixels": sum(m["valid_pixels"] for m in ms),
                           "median_rel_stderr_irradiance": _median(
                               [m["gt_rel_stderr_irradiance"]["median"] for m in ms])}
                       for s, ms in sorted(by_scene.items())},
        }
        atomic_write_json(outputs.root / "card.json", card)
        lines = [f"# Dataset card: {manifest.name}", "",
                 f"- tasks (variant x crop): {card['tasks']}, valid pixels: "
                 f"{card['valid_pixels']}",
                 f"- GT: {card['gt_resolution']}^2 cells per pixel, stored as {card['store']}",
                 f"- on disk: {card['bytes'] / 2**20:.1f} MiB "
                 f"({card['bytes'] / max(card['tasks'], 1) / 2**20:.2f} MiB per crop)",
                 f"- rays traced: {sum(card['rays'].values()):,} "
                 f"(features {card['rays']['features']:,}, GT {card['rays']['gt']:,}, "
                 f"buffers {card['rays']['buffers']:,})",
                 f"- task time: {card['task_seconds']:.1f} s", "",
                 "| base scene | crops | valid pixels | median rel. std. error of GT irradiance |",
                 "|---|---|---|---|"]
        for s, d in card["scenes"].items():
            err = d["median_rel_stderr_irradiance"]
            lines.append(f"| {s} | {d['crops']} | {d['valid_pixels']} | "
                         f"{'n/a' if err is None else f'{err:.2%}'} |")
        atomic_write_text(outputs.root / "card.md", "\n".join(lines) + "\n")


def _median(xs: list[float | None]) -> float | None:
    vals = [x for x in xs if x is not None]
    return float(np.median(vals)) if vals else None
