"""``python -m pipeline import-scene FILE --out DIR``: import a scene and render its preview."""

from __future__ import annotations

import argparse

from pipeline.errors import EXIT_OK


def run_import(args: argparse.Namespace) -> int:
    from pipeline.imaging import auto_exposure, tonemap
    from pipeline.render.preview import render_preview
    from pipeline.render.variant import init_mitsuba
    from pipeline.scenes.importer import import_scene
    from pipeline.storage.images import write_image

    mi = init_mitsuba("llvm_ad_rgb")
    result = import_scene(args.file, args.out, args.allow_missing_textures)
    print(f"{args.file}: {result.format} -> {result.xml} and {result.usd}")
    for w in result.warnings:
        print(f"  warning: {w}")
    if args.preview_spp > 0:
        from pipeline.scenes.mitsuba_xml import write_xml

        preview = result.scene.copy()
        w, h = preview.film_size() or (args.preview_width, args.preview_width)
        pw = min(args.preview_width, w)
        ph = max(1, round(h * pw / w))
        preview.set_film_size(pw, ph)
        staged = args.out / ".preview.xml"
        write_xml(preview, staged)
        try:
            scene = mi.load_file(str(staged))
        finally:
            staged.unlink(missing_ok=True)
        image = render_preview(mi, scene, args.preview_spp, 8, 0)
        write_image(args.out / "preview.png", tonemap(image, auto_exposure(image)))
        print(f"  preview: {args.out / 'preview.png'} ({pw} x {ph}, {args.preview_spp} spp, "
              f"mean {float(image.mean()):.4g})")
    print(f"{len(result.warnings)} warning(s); details in {args.out / 'import.json'}")
    return EXIT_OK
