"""What every method of one scene's evaluation shares: its context, its interface, its guides.

``EvalContext`` holds the scene, the depth, the seed and the chosen pixel, and makes (once) the
dense-pilot guides of the oracles; ``GuideConfig`` says how a pilot-built per-pixel guide is
made and used; ``Method`` is what a method implements. The methods (``methods``, ``sdtree``)
import this module, and only the registry (``registry.make_method``) imports the methods.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from pipeline.directions.square import square_to_local
from pipeline.eval.budget import BudgetRun
from pipeline.eval.pilot import PilotGuide, pilot_guides
from pipeline.manifest.method_names import ORACLE_DEPTHS, guide_token
from pipeline.manifest.schema import EvalConfig
from pipeline.seeds import uint32_seed

SQUARE_RES = 64
_SETTINGS = EvalConfig()  # the schema's defaults, declared there once


@dataclass(frozen=True)
class GuideConfig:
    """How a pilot-built per-pixel guide is made and used (DESIGN.md section 7)."""

    target: str = _SETTINGS.guide_target
    """"T": the part of L_i that NEE does not sample well; "L": the full L_i."""
    frame: str = _SETTINGS.guide_frame
    """The square's frame: "pixel" (the pixel centre's vertex), "vertex" (each path's own vertex
    where it agrees with the pixel centre's, else no guiding) or "tile"."""
    alpha_max: float = _SETTINGS.alpha_max
    """Largest selection probability."""
    alpha_z: float = _SETTINGS.alpha_z
    """Shrinkage of the selection probability toward 0 (``pilot.choose_alpha``'s ``z``)."""
    gate: bool = _SETTINGS.gate
    """Render with Mitsuba's ``path`` when the guide's predicted variance ratio times its
    measured cost per sample does not promise a gain (``gate``)."""

    @classmethod
    def from_settings(cls, s: EvalConfig) -> GuideConfig:
        """The guide configuration an evaluation's settings give (before a name's tokens).
        Without NEE the target is "L": nothing is left to NEE."""
        target = s.guide_target if s.nee == "on" else "L"
        return cls(target, s.guide_frame, s.alpha_max, s.alpha_z, s.gate)

    @property
    def pilot_frame(self) -> str:
        """The frame the pilot traces in: the "vertex" frame uses the "pixel" frame's pilot."""
        return "pixel" if self.frame == "vertex" else self.frame

    def with_tokens(self, tokens: list[str]) -> GuideConfig:
        """This configuration with a method name's suffix tokens applied (``guide_token``:
        "T"/"L", a frame, "aNN", "zX", "gate"/"nogate"). ValueError if one is unknown."""
        cfg = self
        for t in tokens:
            key, value = guide_token(t)
            cfg = replace(cfg, **{key: value})
        return cfg


@dataclass
class EvalContext:
    """What every method of one scene's evaluation shares."""

    mi: Any
    scene: Any
    max_depth: int
    seed: int
    pixel: tuple[int, int]
    """(x, y) of the pixel whose guiding distributions the report shows."""
    settings: EvalConfig = _SETTINGS
    """The evaluation's settings: oracle pilot density, ``samples``' depth and density, and the
    default guide configuration of the oracles and ``samples``."""
    tile: int = 8
    """Tile side in pixels of the oracles' tile frames (``oracle-dD-tile``)."""
    pt_variance: np.ndarray | None = None
    """(P,) the path tracer's luminance variance per sample of each pixel, from the reference's
    rounds (given to the oracles' gate, as their GT is)."""
    ref_luminance: np.ndarray | None = None
    """(P,) the reference's luminance."""
    _oracle: dict[tuple, dict[int, PilotGuide]] = field(default_factory=dict)
    oracle_s: float = 0.0
    shared: dict[str, Any] = field(default_factory=dict)
    """What one method leaves for another (the partition ``ours`` chose, for ``oracle``), and
    what is loaded once (the learned checkpoint)."""

    @property
    def nee(self) -> bool:
        """Next-event estimation in every method (``EvalConfig.nee``)."""
        return self.settings.nee == "on"

    def path_integrator(self) -> Any:
        """The unguided path tracer of this evaluation: Mitsuba's ``path`` with NEE, the
        ``guided`` integrator without a guide and without NEE otherwise (``path`` has no
        switch)."""
        if self.nee:
            return self.mi.load_dict({"type": "path", "max_depth": self.max_depth})
        from pipeline.render.guided.integrator import guided_integrator

        return guided_integrator(self.max_depth, None, nee=False)

    def guided_integrator(self, guide: Any) -> Any:
        """The ``guided`` integrator with ``guide``, at this evaluation's depth and NEE."""
        from pipeline.render.guided.integrator import guided_integrator

        return guided_integrator(self.max_depth, guide, nee=self.nee)

    def learned(self) -> Any:
        """The learned methods' checkpoint (``EvalConfig.checkpoint``; None: the shipped one),
        loaded once."""
        if "checkpoint" not in self.shared:
            from pipeline.adaptive.checkpoint import load_checkpoint

            self.shared["checkpoint"] = load_checkpoint(self.settings.checkpoint)
        return self.shared["checkpoint"]

    @property
    def guide(self) -> GuideConfig:
        """The default guide configuration of the oracles and ``samples``."""
        return GuideConfig.from_settings(self.settings)

    @property
    def size(self) -> tuple[int, int]:
        w, h = self.scene.sensors()[0].film().size()
        return int(w), int(h)

    def pilot(self, cfg: GuideConfig, depths: list[int], spl: int, seed: int) -> dict[int,
                                                                                  PilotGuide]:
        """Pilot guides of ``depths`` made as ``cfg`` says (``GuideConfig.pilot_frame``)."""
        guides = pilot_guides(self.mi, self.scene, depths, spl, self.max_depth, seed,
                              cfg.alpha_max, target=cfg.target, frame=cfg.pilot_frame,
                              tile=self.tile, alpha_z=cfg.alpha_z)
        return {d: replace(g, frame=cfg.frame) for d, g in guides.items()}

    def oracle_guides(self, cfg: GuideConfig) -> dict[int, PilotGuide]:
        """The dense-pilot guides of every oracle depth for one configuration, made once."""
        key = (cfg.target, cfg.pilot_frame, cfg.alpha_max, cfg.alpha_z)
        if key not in self._oracle:
            t0 = time.perf_counter()
            self._oracle[key] = self.pilot(cfg, list(ORACLE_DEPTHS), self.settings.oracle_spl,
                                           uint32_seed(self.seed, "oracle"))
            self.oracle_s += time.perf_counter() - t0
        return {d: replace(g, frame=cfg.frame) for d, g in self._oracle[key].items()}

    def pixel_frame(self) -> tuple[np.ndarray, np.ndarray, bool]:
        """(position, normal, valid) of the chosen pixel's first vertex (pixel centre)."""
        from pipeline.render.firsthit import first_hits

        x, y = self.pixel
        hits = first_hits(self.mi, self.scene, np.array([[x + 0.5, y + 0.5]]), seed=self.seed)
        return hits.position[0], hits.normal[0], bool(hits.valid[0])

    def square_directions(self) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """For the chosen pixel's first vertex: (position, world directions at the centres of an
        R x R grid over its square, their cosines); None if the pixel has no such vertex."""
        from pipeline.directions.frames import to_world

        pos, normal, ok = self.pixel_frame()
        if not ok:
            return None
        c = (np.arange(SQUARE_RES) + 0.5) / SQUARE_RES
        u, v = np.meshgrid(c, c, indexing="ij")
        local = np.stack(square_to_local(u.ravel(), v.ravel()), -1)
        world = to_world(local, np.broadcast_to(normal, local.shape))
        return pos, world, local[:, 2]


def square_image(pdf_solid: Any, cos: np.ndarray) -> np.ndarray:
    """Solid-angle densities at ``square_directions`` -> the (R, R) density over the square."""
    p = np.asarray(pdf_solid, np.float64) * np.pi / np.maximum(cos, 1e-12)
    return p.reshape(SQUARE_RES, SQUARE_RES)


class Method:
    """A method of the evaluation: ``run`` renders the scene to a time budget, ``guide_square``
    gives its guiding density over the chosen pixel's square (None: it has none)."""

    name = ""
    application = "render"
    """"render" (an image of the scene), or the biased application it makes
    (``method_names.APPLICATIONS``): its reference and baseline."""
    unbiased = True
    """False: a biased estimator (a field's gather, a denoiser), not tested for bias."""
    runs_after_ours = False
    """True: it uses what the learned method of the same repeat left (its partition)."""

    def run(self, ec: EvalContext, budget_s: float, seed: int, on_round=None) -> BudgetRun:
        raise NotImplementedError

    def guide_square(self, ec: EvalContext) -> np.ndarray | None:
        return None
