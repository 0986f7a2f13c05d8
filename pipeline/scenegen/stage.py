"""The scenegen stage: base scenes (procedural or imported) -> randomized variants (section 6.1).

Tasks, per manifest entry ``scenegen.scenes[i]`` named N:
- ``N.base``: the base scene as it is (its preview and description);
- ``N.vKKK``: variant K, drawn from the generator of (manifest seed, N.vKKK, draw t). A draw that
  comes out degenerate (no emitter, camera inside geometry, black or non-finite preview) is
  recorded with its reason and redrawn, up to ``max_tries`` draws; then the task fails, reported.

Each task folder is self-contained: ``scene.xml`` (Mitsuba 3, loads as written), ``scene.usda``,
its meshes and textures, ``preview.png`` / ``preview.exr`` and ``meta.json`` (base, seed, drawn
values, rejected draws, import warnings). ``finalize`` writes ``contact_sheet.png`` (every variant),
``bases.png`` (every base) and ``dataset.json`` beside the task folders.
"""

from __future__ import annotations

import hashlib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from pipeline.errors import InputError
from pipeline.manifest import Manifest
from pipeline.manifest.schema import Randomizers, scene_entry_name
from pipeline.runner import Stage, StageOutputs, Task, TaskContext
from pipeline.scenes.checks import check_scene
from pipeline.scenes.mitsuba_xml import write_xml
from pipeline.scenes.model import SceneDesc
from pipeline.storage import atomic_write_json, write_exr


def _is_builtin(spec: str) -> bool:
    return "/" not in spec and "." not in spec


def _file_sha(path: Path) -> str:
    try:
        return hashlib.sha256(path.read_bytes()).hexdigest()[:16]
    except OSError:
        return "missing"


class ScenegenStage(Stage):
    name = "scenegen"
    code_packages = ("pipeline.scenes", "pipeline.render", "pipeline.storage")

    def section(self, manifest: Manifest) -> dict[str, Any]:
        # Per-scene settings travel in the task inputs, so adding a scene or more variants to
        # the manifest leaves the other tasks done.
        return {"seed": manifest.seed, "variant": manifest.render.variant,
                "max_depth": manifest.render.max_depth,
                "scenegen": manifest.scenegen.model_dump(mode="json",
                                                         exclude={"scenes", "randomize"})}

    def tasks(self, manifest: Manifest, upstream: Mapping[str, StageOutputs]) -> list[Task]:
        out: list[Task] = []
        for entry in manifest.scenegen.scenes:
            name = scene_entry_name(entry)
            sha = "builtin" if _is_builtin(entry.base) else _file_sha(
                manifest.resolve_path(entry.base))
            base = {"base": entry.base, "base_sha": sha, "name": name,
                    "allow_missing_textures": entry.allow_missing_textures}
            cfg = (entry.randomize or manifest.scenegen.randomize).model_dump(mode="json")
            out.append(Task(f"{name}.base", {**base, "variant": None}))
            out += [Task(f"{name}.v{v:03d}", {**base, "variant": v, "randomize": cfg})
                    for v in range(entry.variants)]
        return out

    # ------------------------------------------------------------------------------------------
    def _base_scene(self, ctx: TaskContext) -> tuple[SceneDesc, str, list[str]]:
        sg = ctx.manifest.scenegen
        spec = ctx.task.inputs["base"]
        if _is_builtin(spec):
            from pipeline.scenegen.base import BASE_SCENES, build_base_scene

            scene = build_base_scene(spec, ctx.out_dir, sg.image_width, sg.image_height)
            return scene, BASE_SCENES[spec].description, []
        from pipeline.scenes.importer import gather_assets, load_scene_desc

        path = ctx.manifest.resolve_path(spec)
        scene, fmt, warnings = load_scene_desc(path, ctx.out_dir,
                                               ctx.task.inputs["allow_missing_textures"])
        check_scene(scene, str(path))
        scene = gather_assets(scene, ctx.out_dir)
        scene.set_film_size(sg.image_width, sg.image_height)
        return scene, f"imported from {path.name} ({fmt})", warnings

    def run_task(self, ctx: TaskContext) -> None:
        from pipeline.imaging import auto_exposure, tonemap
        from pipeline.render.preview import render_preview
        from pipeline.render.variant import init_mitsuba
        from pipeline.scenegen.preview import degenerate_reason, measure_frame
        from pipeline.scenegen.randomize import randomize
        from pipeline.scenes.usd import write_usd
        from pipeline.storage.images import write_image

        mi = init_mitsuba(ctx.manifest.render.variant, threads=ctx.threads)
        sg, out = ctx.manifest.scenegen, ctx.out_dir
        base, description, warnings = self._base_scene(ctx)
        xml = out / "scene.xml"
        variant = ctx.task.inputs["variant"]
        rejected: list[dict[str, Any]] = []
        drawn: list[dict[str, Any]] = []
        scene = base
        if variant is None:
            write_xml(base, xml)
            loaded = mi.load_file(str(xml))
            image = render_preview(mi, loaded, sg.preview_spp, ctx.manifest.render.max_depth,
                                   ctx.seed32("preview"))
            reason = degenerate_reason(mi, base, loaded, image, sg.black_threshold)
            if reason:
                raise InputError(f"base scene {ctx.task.inputs['base']}: {reason}")
        else:
            cfg = Randomizers.model_validate(ctx.task.inputs["randomize"])
            write_xml(base, xml)
            frame = measure_frame(mi, mi.load_file(str(xml)), base)
            for t in range(sg.max_tries):
                scene, record = randomize(base, cfg, frame, ctx.rng("draw", t), out)
                write_xml(scene, xml)
                loaded = mi.load_file(str(xml))
                image = render_preview(mi, loaded, sg.preview_spp,
                                       ctx.manifest.render.max_depth, ctx.seed32("preview", t))
                reason = degenerate_reason(mi, scene, loaded, image, sg.black_threshold)
                if reason is None:
                    drawn = record.entries
                    break
                rejected.append({"draw": t, "reason": reason, "drawn": record.entries})
            else:
                reasons = "; ".join(f"draw {r['draw']}: {r['reason']}" for r in rejected)
                raise RuntimeError(f"no usable variant in {sg.max_tries} draws ({reasons})")
            _remove_unused_textures(scene, out)
        write_usd(scene, out / "scene.usda")
        write_exr(out / "preview.exr", {"preview": image})
        write_image(out / "preview.png", tonemap(image, auto_exposure(image)))
        atomic_write_json(out / "meta.json", {
            "task": ctx.task.id, "base": ctx.task.inputs["base"], "name": ctx.task.inputs["name"],
            "description": description, "variant": variant, "seed": ctx.manifest.seed,
            "drawn": drawn, "rejected": rejected, "import_warnings": warnings,
            "preview": {"spp": sg.preview_spp, "mean": float(image.mean()),
                        "width": int(image.shape[1]), "height": int(image.shape[0])}})

    def finalize(self, manifest: Manifest, outputs: StageOutputs) -> None:
        import json

        import OpenImageIO as oiio

        from pipeline.scenegen.contact_sheet import contact_sheet

        tiles: dict[str, list[tuple[str, Any]]] = {"base": [], "variant": []}
        entries = []
        for tid, folder in sorted(outputs.tasks.items()):
            meta = json.loads((folder / "meta.json").read_text())
            img = oiio.ImageBuf(str(folder / "preview.png")).get_pixels(oiio.UINT8)
            kind = "base" if meta["variant"] is None else "variant"
            label = tid if kind == "variant" else f"{meta['name']}"
            tiles[kind].append((label, img))
            entries.append({"task": tid, "folder": folder.name, "kind": kind,
                            "base": meta["base"], "description": meta["description"],
                            "rejected_draws": len(meta["rejected"]),
                            "preview_mean": meta["preview"]["mean"]})
        root = outputs.root
        if tiles["variant"]:
            contact_sheet(tiles["variant"], root / "contact_sheet.png",
                          f"{manifest.name}: {len(tiles['variant'])} variants "
                          f"({manifest.scenegen.preview_spp} spp, auto exposure)")
        if tiles["base"]:
            contact_sheet(tiles["base"], root / "bases.png",
                          f"{manifest.name}: {len(tiles['base'])} base scenes")
        atomic_write_json(root / "dataset.json", {"manifest": manifest.name, "scenes": entries})


def _remove_unused_textures(scene: SceneDesc, out: Path) -> None:
    """Textures the variant no longer uses (redrawn ones, those of rejected draws)."""
    used = {(out / str(p.props[k])).resolve() for p, k in scene.filenames()}
    for f in (out / "textures").glob("*"):
        if f.is_file() and f.resolve() not in used:
            f.unlink()
