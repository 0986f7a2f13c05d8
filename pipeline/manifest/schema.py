"""The manifest schema: every field documented where it is declared (nerfstudio-style).

Unknown keys are errors everywhere (``extra="forbid"``). Stage sections are filled in as the stages
arrive; values follow the paper (section 6) and DESIGN.md sections 3-6.
"""

from __future__ import annotations

import os.path
import re
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, PrivateAttr, field_validator, model_validator


class Section(BaseModel):
    """Base of every manifest section: strict, immutable, no unknown keys."""

    model_config = ConfigDict(extra="forbid", frozen=True, strict=False)


class RenderConfig(Section):
    variant: Literal["llvm_ad_rgb", "cuda_ad_rgb"] = Field(
        "llvm_ad_rgb",
        description="Mitsuba variant: llvm_ad_rgb on the CPU; cuda_ad_rgb needs an NVIDIA GPU.",
    )
    max_depth: int = Field(
        8,
        ge=1,
        le=256,
        description="Maximum path depth in Mitsuba's convention (1 = emitters seen directly).",
    )
    rays_per_batch: int = Field(
        1 << 20,
        ge=1,
        le=1 << 24,
        description="Rays traced per Dr.Jit launch; 1 M costs no extra memory (DESIGN.md 10).",
    )


class RunnerConfig(Section):
    workers: int | None = Field(
        None, ge=1, description="Worker processes per stage; default: the number of cores."
    )
    tasks_per_worker: int = Field(
        4,
        ge=1,
        description="A worker process is replaced after this many tasks: Mitsuba's memory grows "
        "across scene loads.",
    )
    device: Literal["cpu", "cuda"] = Field(
        "cpu", description="The torch device of the training stages (--device overrides it); "
        "cuda needs an NVIDIA GPU with a CUDA build of torch.")
    train_processes: int = Field(
        1, ge=1, description="Data-parallel processes of each training task (torch DDP: gloo "
        "on the CPU, NCCL with one GPU each on cuda; --train-processes overrides it). The "
        "weights equal one process's on the same global batch, to float tolerance.")


class HierarchyConfig(Section):
    tile_size: int = Field(25, ge=1, le=512, description="Tile side in pixels (paper: 25).")
    initial_depth: int = Field(1, ge=1, description="Depth of the initial uniform partition.")
    max_depth: int = Field(5, ge=1, le=8, description="Deepest block (depth 5: area 2^-20).")
    max_samples_per_block: int = Field(16, ge=1, description="Cap on samples per block.")
    max_actions: int = Field(100, ge=1, description="Cap on Q-network actions per tile.")

    @model_validator(mode="after")
    def _depths_ordered(self) -> HierarchyConfig:
        if self.initial_depth > self.max_depth:
            raise ValueError(
                f"initial_depth {self.initial_depth} is deeper than max_depth {self.max_depth}"
            )
        return self


Range = tuple[float, float]


def _ordered_range(v: Range | None, name: str) -> None:
    if v is not None and v[0] > v[1]:
        raise ValueError(f"{name}: the range [{v[0]}, {v[1]}] is empty (low > high)")


class CameraRandomizer(Section):
    position_jitter: float = Field(
        0.05, ge=0, le=1, description="Std. dev. of the camera position offset, as a fraction "
        "of the distance to what the camera looks at.")
    target_jitter: float = Field(
        0.05, ge=0, le=1, description="Std. dev. of the look-at point offset, same unit.")
    fov: Range | None = Field(
        None, description="Horizontal field of view drawn uniformly in this range (degrees); "
        "None keeps the scene's.")

    @model_validator(mode="after")
    def _check(self) -> CameraRandomizer:
        _ordered_range(self.fov, "fov")
        if self.fov is not None and not (1 <= self.fov[0] and self.fov[1] <= 170):
            raise ValueError(f"fov: expected degrees within [1, 170], got {list(self.fov)}")
        return self


class LightRandomizer(Section):
    intensity_log10: Range = Field(
        (-1.0, 1.0), description="Each emitter's power is scaled by 10^U(low, high): orders of "
        "magnitude.")
    temperature_k: Range | None = Field(
        (2700.0, 9000.0), description="Colour temperature drawn in this range (kelvin) tints "
        "area, point, spot and constant lights (luminance kept); None: no tint.")
    position_jitter: float = Field(
        0.02, ge=0, le=1, description="Std. dev. of light translation, fraction of the scene's "
        "bounding-box diagonal.")
    size_scale: Range = Field(
        (0.7, 1.5), description="Emitting rectangles, disks and spheres are scaled by U(range) "
        "about their centre.")
    env_rotation: bool = Field(
        True, description="Rotate environment maps and sky models about the up axis.")
    sun_rotation_deg: float = Field(
        15.0, ge=0, le=180, description="Directional lights turn by up to this angle about the "
        "up axis.")

    @model_validator(mode="after")
    def _check(self) -> LightRandomizer:
        _ordered_range(self.intensity_log10, "intensity_log10")
        _ordered_range(self.temperature_k, "temperature_k")
        _ordered_range(self.size_scale, "size_scale")
        if self.size_scale[0] <= 0:
            raise ValueError(f"size_scale: expected > 0, got {list(self.size_scale)}")
        if self.temperature_k is not None and not (1000 <= self.temperature_k[0]
                                                   and self.temperature_k[1] <= 40000):
            raise ValueError(f"temperature_k: expected within [1000, 40000] K, got "
                             f"{list(self.temperature_k)}")
        return self


class MaterialRandomizer(Section):
    albedo_jitter: float = Field(
        0.25, ge=0, le=2, description="Log-normal std. dev. of each reflectance channel.")
    albedo_range: Range = Field(
        (0.02, 0.9), description="Reflectances are clamped to this range.")
    roughness: Range = Field(
        (0.02, 0.5), description="Rough BSDFs draw alpha log-uniformly in this range.")
    swap_probability: float = Field(
        0.2, ge=0, le=1, description="Chance that an opaque BSDF becomes another of diffuse / "
        "rough plastic / rough conductor.")

    @model_validator(mode="after")
    def _check(self) -> MaterialRandomizer:
        _ordered_range(self.albedo_range, "albedo_range")
        _ordered_range(self.roughness, "roughness")
        if not (0 <= self.albedo_range[0] and self.albedo_range[1] <= 1):
            raise ValueError(f"albedo_range: expected within [0, 1], got {list(self.albedo_range)}")
        if self.roughness[0] <= 0:
            raise ValueError(f"roughness: expected > 0, got {list(self.roughness)}")
        return self


class TextureRandomizer(Section):
    patterns: list[Literal["checker", "stripes", "bricks", "noise", "wood"]] = Field(
        ["checker", "stripes", "bricks", "noise", "wood"], min_length=1,
        description="Procedural patterns to draw from.")
    size: int = Field(256, ge=8, le=4096, description="Texture side in pixels.")
    add_probability: float = Field(
        0.0, ge=0, le=1, description="Chance that an untextured diffuse material gets a texture "
        "(0: only textures the scene already has are redrawn).")


class Randomizers(Section):
    """Which randomizers run, with their ranges; a missing (null) one does not run."""

    camera: CameraRandomizer | None = Field(default_factory=CameraRandomizer,
                                            description="View randomization.")
    lights: LightRandomizer | None = Field(default_factory=LightRandomizer,
                                           description="Light randomization.")
    materials: MaterialRandomizer | None = Field(default_factory=MaterialRandomizer,
                                                 description="Material randomization.")
    textures: TextureRandomizer | None = Field(default_factory=TextureRandomizer,
                                               description="Texture randomization.")


class BaseSceneEntry(Section):
    base: str = Field(..., min_length=1, description="A built-in base scene name (see "
                      "'python -m pipeline scenes --list') or a scene file (Mitsuba 3 XML, "
                      "legacy 0.6 XML, USD), relative to the manifest's folder.")
    name: str | None = Field(None, pattern=r"^[A-Za-z0-9][A-Za-z0-9_-]*$",
                             description="Name of the base scene in task ids (default: derived "
                             "from `base`).")
    variants: int = Field(..., ge=0, le=10000, description="Randomized variants to make.")
    randomize: Randomizers | None = Field(None, description="Randomizers for this scene "
                                          "(default: scenegen.randomize).")
    allow_missing_textures: bool = Field(False, description="Legacy 0.6 scenes: a missing "
                                         "texture file becomes a uniform grey (warned) instead "
                                         "of failing the scene.")


class ScenegenConfig(Section):
    image_width: int = Field(64, ge=1, le=8192, description="Film width of every variant.")
    image_height: int = Field(64, ge=1, le=8192, description="Film height of every variant.")
    preview_spp: int = Field(16, ge=1, le=65536, description="Samples per pixel of previews "
                             "and of the black-image check.")
    max_tries: int = Field(8, ge=1, le=100, description="Draws per variant before it is "
                           "reported as failed.")
    black_threshold: float = Field(1e-6, ge=0, description="A preview whose mean radiance is "
                                   "at most this is 'black' and redrawn.")
    randomize: Randomizers = Field(default_factory=Randomizers,
                                   description="Default randomizers of every base scene.")
    scenes: list[BaseSceneEntry] = Field(default_factory=list,
                                         description="Base scenes and their variant counts.")

    @model_validator(mode="after")
    def _unique_names(self) -> ScenegenConfig:
        names = [scene_entry_name(e) for e in self.scenes]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ValueError(f"scenes: base scene names must be unique, repeated: {dup} "
                             "(give entries a `name`)")
        return self


def scene_entry_name(e: BaseSceneEntry) -> str:
    """The name of a base scene entry in task ids."""
    if e.name:
        return e.name
    if "/" not in e.base and "." not in e.base:
        return e.base
    from pathlib import PurePosixPath

    p = PurePosixPath(e.base)
    stem = p.parent.name if p.stem == "scene" and p.parent.name else p.stem
    return "".join(c if c.isalnum() or c in "-_" else "-" for c in stem) or "scene"


SPLITS = ("train", "validation", "test")
"""The dataset splits, in the order the dataset card lists them."""
SplitName = Literal["train", "validation", "test"]


class SplitsConfig(Section):
    """Which base scenes' crops are for training, validation and testing.

    Names are base scene names as task ids spell them (``scene_entry_name``: the entry's ``name``,
    or the built-in name, or the file's stem). A base scene listed nowhere is **train**. All
    variants and crops of a base scene share its split, so no scene is seen in two of them.
    """

    train: list[str] = Field([], description="Base scenes for training (base scenes not listed "
                             "in any split are train too).")
    validation: list[str] = Field([], description="Base scenes held out for model selection "
                                  "(may be empty).")
    test: list[str] = Field([], description="Base scenes held out for testing; every base "
                            "scene eval.scenes renders must be here or in validation.")

    @model_validator(mode="after")
    def _disjoint(self) -> SplitsConfig:
        seen: dict[str, str] = {}
        for split in SPLITS:
            for name in getattr(self, split):
                if name in seen:
                    where = (f"twice in {split}" if seen[name] == split
                             else f"in both {seen[name]} and {split}")
                    raise ValueError(f"base scene {name!r} is listed {where}")
                seen[name] = split
        return self

    def split_of(self, base: str) -> SplitName:
        """The split of base scene ``base`` (train where it is not listed)."""
        for split in ("validation", "test"):
            if base in getattr(self, split):
                return split  # type: ignore[return-value]
        return "train"


def eval_base_scene(entry: str, scenes: list[BaseSceneEntry]) -> str | None:
    """The base scene (its ``scene_entry_name``) an ``eval.scenes`` entry renders, or None.

    A scenegen task id (``N.base``, ``N.vKKK``) belongs to base scene N; a file path or built-in
    name belongs to the entry whose ``base`` is the same path (compared after normalizing, both
    relative to the manifest's folder)."""
    for e in scenes:
        name = scene_entry_name(e)
        if entry == f"{name}.base" or re.fullmatch(rf"{re.escape(name)}\.v\d+", entry):
            return name
    for e in scenes:
        if os.path.normpath(entry) == os.path.normpath(e.base):
            return scene_entry_name(e)
    return None


class GroundtruthConfig(Section):
    crop_size: int = Field(25, ge=1, le=1024, description="Side of the square image crops a "
                           "task computes (pixels); paper tiles are 25.")
    crops_per_variant: int = Field(1, ge=1, le=1000, description="Crops per scene variant, "
                                   "placed at random (seeded) in the image.")
    feature_spp: int = Field(8, ge=1, le=1024, description="Sub-pixel samples for the G "
                             "features (means, variances); sample 0 is the pixel centre.")
    max_chain: int = Field(8, ge=0, le=64, description="Delta (mirror, glass) bounces followed "
                           "to find the first non-specular vertex.")
    gt_resolution: int = Field(
        256, description="GT field grid side over the square; a power of 4 (256 = depth 4)."
    )
    gt_samples_per_cell: int = Field(2, ge=1, le=1024, description="Stratified samples per "
                                     "GT cell; 2 or more give a per-cell error estimate.")
    samples_per_block: list[int] = Field(
        [1, 2, 4, 8, 16], min_length=1, description="Sparse sample buffer densities (SPB), "
        "nested: the largest is traced once per depth and the spb-k buffer holds the statistics "
        "of the first k samples of each block."
    )
    block_depths: list[int] = Field(
        [1, 2, 3, 4, 5], min_length=1, description="Sparse sample buffer resolutions 16^depth: "
        "every depth from 1 to the deepest (a depth's parents come from the one above)."
    )
    parents_per_tile: int = Field(16, ge=1, le=4096, description="Parent blocks per tile whose "
                                  "16 children are sampled at each depth. The depth-(d+1) "
                                  "buffer's parents are drawn among the depth-d blocks the "
                                  "depth-d buffer sampled (the children of its parents), so "
                                  "every stored parent has its stored ancestors; all of them "
                                  "where there are at most this many.")
    parent_uniform_fraction: float = Field(0.25, ge=0, le=1, description="Share of those parents "
                                           "drawn uniformly; the rest proportional to the tile's "
                                           "energy in the depth-d buffer's sample means (never "
                                           "the GT, which is the training target).")
    splits: SplitsConfig = Field(default_factory=SplitsConfig, description="Train / validation "
                                 "/ test assignment of base scenes, e.g. {train: [box-room], "
                                 "test: [slit-room]}; unlisted base scenes are train.")
    second_gt: list[Literal["train", "validation", "test"]] = Field(
        ["test"], description="Splits whose crops also get a second GT field of an "
        "independent seed (gt2 in field.zarr): the noise floor of every score, the GT against "
        "itself (train_r's Fig. 7 table, bench reconstruct).")
    min_gt_samples_per_block: int = Field(
        32, ge=1, description="A block depth is trained (train_r) and scored only where its "
        "GT blocks hold at least this many samples (gt_samples_per_cell times the cells in a "
        "block): a target of 2 samples a block teaches noise. A deeper depth is still traced "
        "and stored.")
    store: Literal["log-half", "float32"] = Field(
        "log-half", description="GT field encoding: float16 of log1p(value / per-pixel scale) "
        "(half the disk; <= 1 % relative error from 1e-4 to 1e8 times the scale), or float32.")

    def gt_samples_per_block(self, depth: int) -> float:
        """GT samples in one depth-``depth`` block (a block finer than a cell: its share)."""
        return self.gt_samples_per_cell * (self.gt_resolution / 4 ** depth) ** 2

    def dense_depths(self) -> list[int]:
        """The block depths whose GT blocks hold at least ``min_gt_samples_per_block``
        samples: those trained and scored."""
        return [d for d in self.block_depths
                if self.gt_samples_per_block(d) >= self.min_gt_samples_per_block]

    @field_validator("gt_resolution")
    @classmethod
    def _power_of_four(cls, v: int) -> int:
        d = 0
        while 4**d < v:
            d += 1
        if v < 4 or 4**d != v:
            raise ValueError(f"must be a power of 4 (4, 16, 64, 256, ...), got {v}")
        return v

    @field_validator("samples_per_block", "block_depths")
    @classmethod
    def _positive_unique(cls, v: list[int]) -> list[int]:
        if any(x < 1 for x in v) or len(set(v)) != len(v):
            raise ValueError(f"must be distinct integers >= 1, got {v}")
        return sorted(v)

    @field_validator("block_depths")
    @classmethod
    def _contiguous(cls, v: list[int]) -> list[int]:
        if sorted(v) != list(range(1, len(v) + 1)):
            raise ValueError(f"must be 1, 2, ..., D (each depth's parents are drawn from the "
                             f"previous depth's buffer), got {v}")
        return v


class RNetworkConfig(Section):
    image_layers: int = Field(6, ge=1, description="Image-space conv layers (Fig. 5: 6).")
    image_kernels: int = Field(100, ge=1, description="Kernels per image conv layer (100).")
    image_kernel_size: int = Field(5, ge=1, description="Image conv kernel side (5).")
    block_features: int = Field(12, ge=1, description="Features per child block (4x4x12).")
    direction_layers: int = Field(3, ge=1, description="Direction-space conv layers (3).")
    direction_kernels: int = Field(50, ge=1, description="Kernels per direction conv layer (50).")
    direction_kernel_size: int = Field(3, ge=1, description="Direction conv kernel side (3).")
    learning_rate: float = Field(1e-4, gt=0, description="Adam learning rate (section 6.1).")
    output: Literal["conserving", "direct"] = Field(
        "conserving", description="conserving: the network gives the shape over a parent's 16 "
        "children (a softmax times their covered fractions) and a kernel over the neighbouring "
        "pixels' sample means gives the parent's integral, its weights from the geometry alone "
        "(networks.conserve: energy kept by construction); direct: the 16 values as they come "
        "out (the checkpoints before it).")
    integral_kernel: int = Field(7, ge=1, le=15, description="Side of the pixel window whose "
                                 "sample means the conserving output's cross-bilateral kernel "
                                 "weighs (odd).")
    integral_layers: int = Field(3, ge=0, description="Image convs (3 x 3) of the kernel's "
                                 "per-pixel bandwidths, over the geometric channels (0: one "
                                 "learned bandwidth per channel for every pixel).")
    integral_kernels: int = Field(32, ge=1, description="Kernels per layer of those convs.")
    count_exponent: float = Field(
        0.0, ge=0, description="The conserving output's kernel bandwidths (their starting "
        "values are those of 1 sample a child) scale by the mean samples a child holds to this "
        "power: a wide window at few samples, a narrow one at many (networks.conserve).")
    spread_level: float | None = Field(
        None, gt=1, description="The conserving output's firefly spreading: a child mean "
        "brighter than this many times its tile's winsorized mean luminance keeps that much in "
        "place and its excess is shared over the tile's pixels in the same child direction "
        "(each tile keeps each child's energy; networks.conserve). None: nothing spread.")

    @field_validator("integral_kernel")
    @classmethod
    def _odd(cls, v: int) -> int:
        if v % 2 == 0:
            raise ValueError(f"must be odd (a window centred on the pixel), got {v}")
        return v


class QNetworkConfig(Section):
    conv_layers: int = Field(2, ge=1, description="Image-space conv layers (Fig. 8: 2).")
    conv_kernels: int = Field(50, ge=1, description="Kernels per conv layer (50).")
    conv_kernel_size: int = Field(3, ge=1, description="Conv kernel side (3).")
    fc_widths: list[int] = Field(
        [128, 64], min_length=1, description="Fully connected widths (the paper gives none)."
    )
    gamma: float = Field(0.5, gt=0, lt=1, description="Discount of the two-step target.")
    epsilon: float = Field(0.01, ge=0, le=1, description="Epsilon-greedy exploration (Alg. 1).")
    learning_rate: float = Field(1e-4, gt=0, description="Adam learning rate (section 6.1).")


R_KINDS = ("image-direction", "image", "direction", "direction-image")
"""The R-network of Fig. 5 (image-direction) and its three alternatives of section 4.2."""


class NetworksConfig(Section):
    r: RNetworkConfig = Field(default_factory=RNetworkConfig, description="The R-network.")
    q: QNetworkConfig = Field(default_factory=QNetworkConfig, description="The Q-network.")


class EvalConfig(Section):
    scenes: list[str] = Field(
        [], description="Test scenes: a scenegen task id (e.g. 'slit-room.v000', rendered by "
        "this run's scenegen stage), the built-in 'cornell-box', or a scene file (Mitsuba 3 XML, "
        "legacy 0.6 XML, USD) relative to the manifest.")
    width: int = Field(96, ge=4, le=4096, description="Evaluation image width (pixels); the "
                       "height keeps the scene's aspect unless height is set.")
    height: int | None = Field(None, ge=4, le=4096, description="Evaluation image height "
                               "(None: from the width and the scene's aspect).")
    max_depth: int | None = Field(None, ge=2, le=64, description="Path depth of every method "
                                  "and the reference, Mitsuba's convention; at least 2, as a "
                                  "guide needs a bounce (None: render.max_depth).")
    reference_spp: int = Field(4096, ge=16, description="Reference path tracing spp (16 "
                               "rounds), cached by scene, resolution, spp and depth.")
    budgets: list[float] = Field([10.0, 30.0, 60.0], min_length=1,
                                 description="Time budgets in seconds (error against time).")
    budget_spp: list[int] | None = Field(
        None, min_length=1, description="Budgets in path-tracer samples a pixel (replaces "
        "budgets): each is the time the path tracer takes for N spp on this film, measured "
        "warm in the same run (median of 3 timed rounds of N/8 spp); the report gives the N "
        "and the seconds.")
    methods: list[str] = Field(
        ["pt", "sdtree", "oracle-d1", "oracle-d2", "oracle-d3", "samples"], min_length=1,
        description="Methods (pipeline.eval.methods): pt, sdtree, oracle-d1..3, samples, "
        "the learned ours, ours-r-only and oracle (the GT on the partition ours chose), and the "
        "biased applications' ours-preview, oracle-preview, oidn-preview, pt-preview, "
        "ours-irradiance, oracle-irradiance, oidn-irradiance, mc-irradiance (ours-* and "
        "oracle-* also as *-indirect: the field of indirect light, direct light by NEE).")
    nee: Literal["on", "off"] = Field("on", description="Next-event estimation in every method "
                                      "(off: light is found by sampled directions only, the "
                                      "paper's stress setting); the reference is the same.")
    checkpoint: str | None = Field(None, description="The learned methods' checkpoint folder "
                                   "(R- and Q-network, model card); None: the shipped one.")
    ours_max_fraction: float = Field(0.25, gt=0, le=1, description="'ours' renders as pt, "
                                     "without Algorithm 2, when Algorithm 2 is predicted to "
                                     "take more than this share of the budget.")
    r_only_spb: int = Field(16, ge=1, le=1024, description="'ours-r-only': samples per block "
                            "of its uniform 4 x 4 blocks.")
    oidn_aux_spp: int = Field(8, ge=1, le=1024, description="'oidn-*': jittered rays a pixel "
                              "of the albedo and normal buffers (their time counted).")
    oracle_spl: int = Field(2, ge=1, le=64, description="Oracle pilot samples per depth-3 leaf.")
    samples_depth: int = Field(2, ge=1, le=3, description="'samples': uniform partition depth.")
    samples_spl: int = Field(2, ge=1, le=64, description="'samples': samples per block.")
    alpha_max: float = Field(0.8, ge=0, lt=1, description="Largest guide selection probability.")
    alpha_z: float = Field(0.0, ge=0, description="Shrinkage of the selection probability: "
                           "alpha leaves 0 only where the pilot's gain exceeds z standard "
                           "errors.")
    guide_target: Literal["T", "L"] = Field("T", description="What the oracles and 'samples' "
                                            "guide toward: T (what NEE misses) or L (all).")
    guide_frame: Literal["pixel", "vertex", "tile"] = Field(
        "vertex", description="The guide's frame: the pixel centre's vertex, each path's own "
        "vertex (where it agrees with the pixel's), or the tile's mean normal.")
    gate: bool = Field(True, description="Render with path where the guide promises no gain "
                       "at its measured cost.")
    test_block: int = Field(8, ge=1, description="Pixel block side of the unbiasedness test.")
    test_alpha: float = Field(0.01, gt=0, lt=1, description="The unbiasedness test's "
                              "family-wise false-alarm rate.")
    test_luminance: bool = Field(False, description="Test each block's luminance (one test a "
                                 "block) rather than each channel.")
    test_floor: bool = Field(True, description="Floor each method's standard error in the "
                             "unbiasedness test at the reference's variance per sample at the "
                             "method's spp (heavy tails its own rounds missed).")
    repeats: int = Field(5, ge=1, le=100, description="Independent runs per method and budget; "
                         "the report gives their mean and median rMSE and each method's ratio "
                         "of means to pt with a paired bootstrap 90 % interval.")
    allow_missing_textures: bool = Field(False, description="Legacy scenes: a missing texture "
                                         "file becomes a uniform grey (with a warning) instead "
                                         "of an error.")

    def depth(self, render: RenderConfig) -> int:
        """The path depth of the evaluation: ``max_depth``, else the render section's."""
        return self.max_depth or render.max_depth

    @field_validator("budgets")
    @classmethod
    def _positive(cls, v: list[float]) -> list[float]:
        if any(not (0 < b < float("inf")) for b in v):
            raise ValueError(f"budgets must be positive seconds, got {v}")
        return v

    @field_validator("budget_spp")
    @classmethod
    def _positive_spp(cls, v: list[int] | None) -> list[int] | None:
        if v is not None and any(n < 1 for n in v):
            raise ValueError(f"budget_spp must be positive sample counts, got {v}")
        return v

    @field_validator("methods")
    @classmethod
    def _known(cls, v: list[str]) -> list[str]:
        from pipeline.manifest.method_names import METHODS, parse_method_name

        bad = []
        for m in v:
            try:
                parse_method_name(m)
            except ValueError:
                bad.append(m)
        if bad or len(set(v)) != len(v):
            raise ValueError(f"unknown or repeated methods {bad or v} (known: {list(METHODS)}, "
                             "oracle-dD-L, oracle-dD-vertex, oracle-dD-tile, ..., ours, "
                             "ours-r-only, oracle, and the applications' ours-preview, "
                             "oidn-preview, ..., mc-irradiance)")
        return v


class TrainRConfig(Section):
    networks: list[Literal["image-direction", "image", "direction", "direction-image"]] = Field(
        list(R_KINDS), min_length=1, description="The R-networks to train and compare (Fig. 7): "
        "image-direction (Fig. 5) and the alternatives of section 4.2.")
    steps: int = Field(20000, ge=1, description="Adam steps per network.")
    batch_size: int = Field(8, ge=1, le=4096, description="Examples per step; an example is one "
                            "crop's image-space maps for one buffer and parent slot.")
    inputs: list[Literal["paper", "extended"]] = Field(
        ["paper"], min_length=1, description="Input sets to train each network on: paper "
        "(section 4.1's 26 G channels and 4 per child) and/or extended (adds the tile-frame "
        "normal and position per pixel and the sample count per child). One task per network "
        "and input set.")
    loss: Literal["score-l2", "field-l2", "rel-l2", "level-l2", "l2", "log-l2"] = Field(
        "score-l2", description="score-l2: each child's squared error and the parent "
        "integral's over the pixel's squared GT level, the evaluation's block error itself "
        "(train_r.loss); field-l2: the same errors "
        "integral's, over the detached prediction times the pixel's level from its own "
        "(detached) integral, never from the target, so the minimiser is the conditional "
        "mean (train_r.loss); rel-l2: squared error over the detached prediction squared "
        "(relative, as the evaluation weighs it; unbiased under zero-mean GT noise); "
        "level-l2: over the detached prediction times the pixel's GT level (an overestimate "
        "of a dark pixel costs in proportion, not at most 1); l2: on "
        "radiance over the tile's scale (unbiased, dominated by bright children); log-l2 "
        "(biased; kept as the counter-example).")
    clip_grad_norm: float | None = Field(None, gt=0, description="Clip the gradient's norm "
                                         "to this before each Adam step (None: no clipping). "
                                         "A clip that acts cuts exactly the rare bright "
                                         "targets and biases the field dark.")
    parent_weight: float = Field(1.0, ge=0.0, description="score-l2, field-l2: the weight of the "
                                 "parent integral's term (the image-space error, Fig. 7's "
                                 "solid lines) beside the mean of the children's.")
    augment: bool = Field(True, description="Random image flips (gradient signs follow) and "
                          "RGB permutations: radiance stays physically valid.")
    dark_stripes: float = Field(0.0, ge=0.0, le=1.0, description="With augment, the "
                                "probability that an example gets a dark stripe: a line of "
                                "pixels whose field (inputs and target) is scaled by one factor "
                                "10^(+-[0.5, 2.5]), darker or brighter with equal odds, like a "
                                "crevice in a lit tile or a lit strip in a dark one.")
    spb_weight_exponent: float = Field(0.0, ge=0.0, le=2.0, description="Each example's "
                                       "loss times its samples per block to this power, over "
                                       "the batch's mean (0: unweighted). The raw means' error "
                                       "falls as 1/spb, so high-spb examples need the network "
                                       "to be more exact than an unweighted loss asks.")
    prior_samples: list[float] = Field([], description="Candidate worths n0 of the network's "
                                       "value as a prior against each child's own samples, "
                                       "(n0 x + n m) / (n0 + n) (networks.shrink). After "
                                       "training, the candidate (or none) with the lowest worst "
                                       "network/raw ratio over spb on the validation split is "
                                       "stored with the weights and used wherever they are. "
                                       "Empty: no shrinking.")
    blend_steps: int = Field(0, ge=0, description="Adam steps of the blend head "
                             "(networks.blend: a learned per-child weight of the samples "
                             "against the network's value), trained after the network with the "
                             "network frozen; it is then a candidate beside prior_samples on "
                             "the validation split. 0: no blend head.")
    blend_hidden: int = Field(16, ge=1, le=256, description="Width of the blend head's two "
                              "hidden 1 x 1 layers.")
    blend_learning_rate: float = Field(1e-3, gt=0, description="Adam's learning rate for the "
                                       "blend head.")
    blend_context: bool = Field(True, description="The blend head also sees how much the "
                                "network disagrees with the samples over the pixel's children "
                                "and over the whole example (networks.blend), not only at the "
                                "child.")
    checkpoint_every: int = Field(200, ge=1, description="Steps between checkpoints in the "
                                  "task's work folder (a kill resumes from the last).")
    keep_best: bool = Field(True, description="Keep the weights of the checkpoint whose "
                            "validation loss was lowest, not the last step's (training on "
                            "noisy targets at batch 8 swings between checkpoints). Without a "
                            "validation split the last step's are kept.")
    log_every: int = Field(20, ge=1, description="Steps between TensorBoard scalars.")
    cached_crops: int = Field(64, ge=1, description="Prepared crops held in memory while "
                              "training (the rest are read from disk as batches need them).")
    threads: int | None = Field(None, ge=1, description="torch CPU threads per task (None: "
                                "the cores of the task's worker, cores / workers).")

    @field_validator("prior_samples")
    @classmethod
    def _positive_priors(cls, v: list[float]) -> list[float]:
        bad = [x for x in v if not x > 0]
        if bad:
            raise ValueError(f"prior_samples must be > 0, got {bad}")
        return v


class TrainQConfig(Section):
    r_network: str = Field("image-direction", description="The train_r task whose R-network "
                           "gives the rewards (and reconstructs at render time).")
    pretrain_crops: int = Field(64, ge=1, description="Train crops whose states make the "
                                "deterministic pre-training set (the first ones by task id).")
    states_per_crop: int = Field(4, ge=1, description="States per crop: random walks of 0 to "
                                 "walk_steps random valid actions from the initial state.")
    walk_steps: int = Field(24, ge=0, description="The longest random walk.")
    blocks_per_state: int = Field(6, ge=1, description="Leaves per state whose two actions are "
                                  "evaluated exhaustively (two-step targets; all if fewer).")
    pretrain_steps: int = Field(4000, ge=0, description="Adam steps of the pre-training.")
    batch_size: int = Field(16, ge=1, description="Blocks per step (each a tile's maps).")
    finetune_episodes: int = Field(16, ge=0, description="Episodes of the stochastic "
                                   "fine-tuning (Algorithm 1), each from a train crop's initial "
                                   "state to the hierarchy limits.")
    replay_size: int = Field(2048, ge=1, description="Replay memory of the fine-tuning.")
    train_per_action: int = Field(4, ge=1, description="Minibatch updates per action taken in "
                                  "the fine-tuning (Algorithm 1 takes one).")
    heldout_crops: int = Field(16, ge=1, description="Test crops for the held-out ranking and "
                               "the Fig. 10 comparison.")
    stop_fraction: float = Field(2e-4, ge=0, description="Algorithm 2's per-pixel stop: a "
                                 "pixel gets no more samples once its best action is worth "
                                 "less than this (relative squared error; paper: 0.02 %).")
    actions_per_step: int = Field(4, ge=1, description="Algorithm 2's actions per tile per "
                                  "step, on distinct leaves, valued by the last step's "
                                  "Q-values (1: the paper's one action; more: fewer tracer "
                                  "launches). Stored with the Q-network; the render uses it.")
    block_stop: float = Field(0.0, ge=0, lt=1, description="Algorithm 2's per-block stop: a "
                              "block (with at least 4 samples) gets no new samples at a pixel "
                              "whose estimated irradiance it carries less than this share of "
                              "(the paper's 0.02 % is 2e-4; 0: none, the default: it lowers "
                              "the samples to about 380 a pixel but raises the guiding "
                              "second moment, docs/algorithm2.md). Stored with the Q-network.")
    checkpoint_every: int = Field(200, ge=1, description="Steps between checkpoints.")
    log_every: int = Field(20, ge=1, description="Steps between TensorBoard scalars.")
    threads: int | None = Field(None, ge=1, description="torch CPU threads (None: the "
                                "worker's cores).")


class Manifest(Section):
    name: str = Field(
        ...,
        pattern=r"^[A-Za-z0-9][A-Za-z0-9_.-]*$",
        description="Run name; outputs go to runs/<name>/ by default.",
    )
    seed: int = Field(
        ..., ge=0, lt=2**63, description="Root of every random choice of every stage."
    )
    render: RenderConfig = Field(default_factory=RenderConfig, description="Renderer settings.")
    runner: RunnerConfig = Field(default_factory=RunnerConfig, description="Executor settings.")
    hierarchy: HierarchyConfig = Field(
        default_factory=HierarchyConfig, description="Tiles and block hierarchy limits."
    )
    scenegen: ScenegenConfig = Field(
        default_factory=ScenegenConfig, description="Base scenes and randomized variants."
    )
    groundtruth: GroundtruthConfig = Field(
        default_factory=GroundtruthConfig, description="GT fields and sparse sample buffers."
    )
    networks: NetworksConfig = Field(
        default_factory=NetworksConfig, description="Network sizes and optimizer settings."
    )
    train_r: TrainRConfig = Field(default_factory=TrainRConfig, description="Training and "
                                  "comparison of the R-networks.")
    train_q: TrainQConfig = Field(default_factory=TrainQConfig, description="Training of the "
                                  "Q-network and the comparison of Fig. 10.")
    eval: EvalConfig = Field(default_factory=EvalConfig, description="Test scenes, budgets "
                             "and methods of the evaluation.")
    _source_dir: Path | None = PrivateAttr(default=None)
    """The manifest file's folder (set by load_manifest): relative paths resolve against it."""

    def resolve_path(self, p: str) -> Path:
        """A path from the manifest, relative to the manifest's folder (or the working dir)."""
        path = Path(p)
        if path.is_absolute() or self._source_dir is None:
            return path
        return self._source_dir / path

    @model_validator(mode="after")
    def _splits_known_and_eval_held_out(self) -> Manifest:
        names = [scene_entry_name(e) for e in self.scenegen.scenes]
        splits = self.groundtruth.splits
        for split in SPLITS:
            unknown = [n for n in getattr(splits, split) if n not in names]
            if unknown:
                raise ValueError(
                    f"groundtruth.splits.{split}: unknown base scene(s) {unknown} (the base "
                    f"scenes of scenegen.scenes: {', '.join(names) or 'none'})")
        leaks = {}
        for entry in self.eval.scenes:
            base = eval_base_scene(entry, self.scenegen.scenes)
            if base is not None and splits.split_of(base) == "train":
                leaks[entry] = base
        if leaks:
            bases = sorted(set(leaks.values()))
            raise ValueError(
                f"eval.scenes {list(leaks)}: their base scene(s) {bases} are in the train split "
                f"of groundtruth.splits (unlisted base scenes are train); list them under test "
                f"or validation")
        return self

    @model_validator(mode="after")
    def _depths_within_hierarchy(self) -> Manifest:
        deepest = max(self.groundtruth.block_depths)
        if deepest > self.hierarchy.max_depth:
            raise ValueError(
                f"groundtruth.block_depths goes to {deepest}, deeper than hierarchy.max_depth "
                f"{self.hierarchy.max_depth}"
            )
        return self
