# The biased applications of the reconstructed fields (paper section 7.3): the fast preview and
# the irradiance image of ours and of the oracle (the GT field on ours's partition) against Open
# Image Denoise on the Monte Carlo image of the same time, and that raw image, everything
# counted: the four shared legacy scenes (../shared/scenes beside the repository) and the
# narrow-opening scenes of indirect.yaml. The checkpoint is the shipped one (pipeline/models/cpu).
# The scenes, seed, width and reference are learned.yaml's, so the path references are the same.
# Fields are documented in pipeline/manifest/schema.py.
name: applications
seed: 11

render:
  variant: llvm_ad_rgb
  max_depth: 8

scenegen:                   # the narrow-opening scenes, unrandomized
  image_width: 64
  image_height: 64
  preview_spp: 16
  scenes:
    - {base: slit-room, variants: 0}
    - {base: half-open-door, variants: 0}
    - {base: sunlit-opening, variants: 0}

groundtruth:
  splits:
    test: [slit-room, half-open-door, sunlit-opening]

eval:
  scenes:
    - ../../shared/scenes/veach-lamp/scene.xml
    - ../../shared/scenes/torus/scene.xml
    - ../../shared/scenes/sponza/scene.xml
    - ../../shared/scenes/living-room/scene.xml
    - slit-room.base
    - half-open-door.base
    - sunlit-opening.base
  # The paper's regime of the previews and irradiance (section 7.3: 16 spp): budgets in
  # samples of the path tracer on this film, 256 px wide, 5 repeats.
  width: 256
  reference_spp: 32768
  budget_spp: [16, 64]
  repeats: 5
  methods: [ours-preview, oracle-preview, oidn-preview, pt-preview,
            ours-irradiance, oracle-irradiance, oidn-irradiance, mc-irradiance]
  nee: "on"
