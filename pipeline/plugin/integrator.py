"""``learned_guiding``: Algorithm 2 and the R-network before the render, then guided rendering
(paper section 7; DESIGN.md section 7).

A Mitsuba 3 integrator plugin. On its first ``render`` of a scene it traces the film's G-buffer
features, runs Algorithm 2 with the checkpoint's Q-network (new incident radiance samples traced
on demand), reconstructs every pixel's field with the R-network, chooses each pixel's selection
probability (``adaptive.guide.field_alpha``) and then renders as the ``guided`` integrator does:
path tracing whose first non-specular vertex samples one-sample MIS between the BSDF and the
pixel's learned guide. The estimator is unbiased for any guide (alpha < 1), so a poor field costs
variance, not correctness. The guide is kept for later renders of the same scene and film size.

Parameters (XML)::

    <integrator type="learned_guiding">
        <string name="checkpoint" value="path/to/checkpoint"/>  <!-- default: the shipped one -->
        <integer name="max_depth" value="8"/>
        <boolean name="nee" value="true"/>
        <float name="alpha_max" value="0.5"/>
        <integer name="seed" value="0"/>
    </integrator>

``stats`` (after a render) has the time of each preprocessing part and the guide's statistics.
"""

from __future__ import annotations

import time
from typing import Any

import mitsuba as mi
import numpy as np

NAME = "learned_guiding"
_REGISTERED: set[str] = set()


def _plugin_class() -> type:
    from pipeline.render.guided.integrator import _integrator_class

    base = _integrator_class()

    class LearnedGuidingIntegrator(base):
        """The ``guided`` integrator whose guide is built by the learned method."""

        def __init__(self, props: Any) -> None:
            super().__init__(props)
            ck = props.get("checkpoint", "")
            self.checkpoint = str(ck) if ck else None
            self.alpha_max = float(props.get("alpha_max", 0.5))
            self.seed = int(props.get("seed", 0))
            self.stats: dict[str, Any] = {}
            self._key: tuple | None = None

        def to_string(self) -> str:
            return (f"LearnedGuidingIntegrator[max_depth = {self.max_depth}, nee = {self.nee}, "
                    f"checkpoint = {self.checkpoint or 'shipped'}]")

        def prepare_guide(self, scene: Any) -> None:
            """Algorithm 2, the R-network and the selection probability for ``scene``'s film
            (once per scene and film size)."""
            width, height = (int(x) for x in scene.sensors()[0].film().size())
            key = (id(scene), width, height)
            if self._key == key:
                return
            from pipeline.adaptive.checkpoint import load_checkpoint
            from pipeline.adaptive.guide import field_pixel_guide, learn_field
            from pipeline.seeds import uint32_seed

            t0 = time.perf_counter()
            ck = load_checkpoint(self.checkpoint)
            depth = self.max_depth if self.max_depth > 0 else 64
            field, times = learn_field(mi, scene, ck, depth, self.seed)
            guide, alpha = field_pixel_guide(mi, scene, field, self.alpha_max,
                                             uint32_seed(self.seed, "alpha"), ck.max_chain)
            self.set_guide(guide)
            a = alpha.alpha[field.valid]
            self.stats = {"algorithm2_s": times["total_s"], "trace_s": times["trace_s"],
                          "q_s": times["q_s"], "r_s": times["r_s"], "steps": times["steps"],
                          "preprocess_s": time.perf_counter() - t0,
                          "samples_per_pixel": float(field.samples[field.valid].mean())
                          if a.size else 0.0,
                          "alpha_mean": float(a.mean()) if a.size else 0.0,
                          "leaves_per_tile": float(np.mean(field.leaves)),
                          "checkpoint": str(ck.folder)}
            self._key = key

        def render(self, scene: Any, sensor: Any = 0, seed: int = 0, spp: int = 0,
                   develop: bool = True, evaluate: bool = True) -> Any:
            self.prepare_guide(scene)
            return super().render(scene, sensor, seed, spp, develop, evaluate)

    return LearnedGuidingIntegrator


def register() -> None:
    """Register ``learned_guiding`` for the active Mitsuba variant (idempotent)."""
    variant = mi.variant()
    if variant is None:
        raise RuntimeError(f"set a Mitsuba variant before registering {NAME!r}")
    if variant in _REGISTERED:
        return
    from pipeline.render.guided.integrator import register as register_guided

    register_guided()
    cls = _plugin_class()
    mi.register_integrator(NAME, lambda props: cls(props))
    _REGISTERED.add(variant)
