"""Where the learned field's working set lives: the peak resident growth of ``learn_field`` at
256 px on a scene, once on a new scene object (its kernels compiled) and once more on the same
one (``docs/algorithm2.md``). Usage: ``PYTHONPATH=. python tools/pilots/field_memory.py SCENE``."""

from __future__ import annotations

import gc
import sys
import tempfile
from pathlib import Path


def main(scene_spec: str, width: int = 256) -> None:
    from pipeline.render.variant import init_mitsuba

    mi = init_mitsuba("llvm_ad_rgb", source="x")
    from pipeline.adaptive.checkpoint import load_checkpoint
    from pipeline.adaptive.guide import learn_field
    from pipeline.eval.scene_eval import prepare_scene
    from pipeline.manifest.schema import EvalConfig
    from pipeline.memory import release, reset_peak, resident
    from pipeline.render.scenes import load_scene

    ck = load_checkpoint(None)
    root = Path(tempfile.mkdtemp())

    def scene_at(w: int):
        xml, _ = prepare_scene(scene_spec, root / f"w{w}", EvalConfig(width=w))
        return load_scene(str(xml))

    learn_field(mi, scene_at(64), ck, 8, 0)  # the kernels a first build compiles
    scene = scene_at(width)
    for tag in ("new scene", "same scene"):
        gc.collect()
        release()
        reset_peak()
        base = resident()
        field, times = learn_field(mi, scene, ck, 8, 0)
        growth = resident("VmHWM") - base
        n = field.valid.size
        print(f"{tag}: {n} pixels, peak growth {growth / 2**20:.0f} MB, {growth / n:.0f} B/px, "
              f"{times['total_s']:.1f} s", flush=True)
        del field
        gc.collect()
        release()


if __name__ == "__main__":
    main(sys.argv[1])
