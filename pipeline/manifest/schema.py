"""The manifest schema: every field documented where it is declared (nerfstudio-style).

Unknown keys are errors everywhere (``extra="forbid"``). Stage sections are filled in as the stages
arrive; values follow the paper (section 6) and DESIGN.md sections 3-6.
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator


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


class ScenegenConfig(Section):
    base_scenes: int = Field(2, ge=1, description="Number of base scenes (paper: 20).")
    variants_per_scene: int = Field(
        2, ge=1, description="Randomized variants per base scene (paper: ~15, ~300 in all)."
    )
    image_width: int = Field(64, ge=1, le=8192, description="Rendered image width in pixels.")
    image_height: int = Field(64, ge=1, le=8192, description="Rendered image height in pixels.")


class GroundtruthConfig(Section):
    gt_resolution: int = Field(
        256, description="GT field grid side over the square; a power of 4 (256 = depth 4)."
    )
    samples_per_block: list[int] = Field(
        [1, 2, 4, 8, 16], min_length=1, description="Sparse sample buffer densities (SPB)."
    )
    block_depths: list[int] = Field(
        [1, 2, 3, 4, 5], min_length=1, description="Sparse sample buffer resolutions 16^depth."
    )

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


class RNetworkConfig(Section):
    image_layers: int = Field(6, ge=1, description="Image-space conv layers (Fig. 5: 6).")
    image_kernels: int = Field(100, ge=1, description="Kernels per image conv layer (100).")
    image_kernel_size: int = Field(5, ge=1, description="Image conv kernel side (5).")
    block_features: int = Field(12, ge=1, description="Features per child block (4x4x12).")
    direction_layers: int = Field(3, ge=1, description="Direction-space conv layers (3).")
    direction_kernels: int = Field(50, ge=1, description="Kernels per direction conv layer (50).")
    direction_kernel_size: int = Field(3, ge=1, description="Direction conv kernel side (3).")
    learning_rate: float = Field(1e-4, gt=0, description="Adam learning rate (section 6.1).")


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


class NetworksConfig(Section):
    r: RNetworkConfig = Field(default_factory=RNetworkConfig, description="The R-network.")
    q: QNetworkConfig = Field(default_factory=QNetworkConfig, description="The Q-network.")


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

    @model_validator(mode="after")
    def _depths_within_hierarchy(self) -> Manifest:
        deepest = max(self.groundtruth.block_depths)
        if deepest > self.hierarchy.max_depth:
            raise ValueError(
                f"groundtruth.block_depths goes to {deepest}, deeper than hierarchy.max_depth "
                f"{self.hierarchy.max_depth}"
            )
        return self
