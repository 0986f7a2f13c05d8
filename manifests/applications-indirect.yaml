# Four of applications.yaml's scenes with the fields of indirect light: Algorithm 2's samples and the
# GT leave out the emission of their first hit, and direct light comes from next-event
# estimation at the vertex (ours-*-indirect, oracle-*-indirect), against the raw Monte Carlo
# images of the same run. One budget (the field methods' preprocessing dominates the smaller
# one of applications.yaml). Fields are documented in pipeline/manifest/schema.py.
name: applications-indirect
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

groundtruth:
  splits:
    test: [slit-room]

eval:
  scenes:
    - ../../shared/scenes/veach-lamp/scene.xml
    - ../../shared/scenes/sponza/scene.xml
    - ../../shared/scenes/living-room/scene.xml
    - slit-room.base
  # The paper's regime of the previews and irradiance (section 7.3: 16 spp): budgets in
  # samples of the path tracer on this film, 256 px wide, 5 repeats.
  width: 256
  reference_spp: 32768
  budget_spp: [16, 64]
  repeats: 5
  methods: [ours-preview-indirect, oracle-preview-indirect, pt-preview,
            ours-irradiance-indirect, oracle-irradiance-indirect, mc-irradiance]
  nee: "on"
