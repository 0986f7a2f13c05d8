# learned.yaml with NEE off (the paper's stress setting, where guiding has the most to gain):
# the same scenes, budgets and methods. Fields are documented in pipeline/manifest/schema.py.
name: learned-nee-off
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
    # sunlit-opening is lit by a sun (a delta emitter): without NEE no method can reach it, and
    # eval-scene refuses the combination.
  # The paper's regime (section 7: guiding at about 1,400 path-tracer spp): budgets in samples
  # of the path tracer on this film, 256 px wide, 5 repeats. A reference that reference_adequacy
  # finds too noisy for these budgets is said so in the report (about 100x the methods' spp
  # would be needed; 2 CPU cores cannot pay it at 256 px).
  width: 256
  reference_spp: 32768
  budget_spp: [350, 1400]
  repeats: 5
  methods: [pt, sdtree, ours, ours-r-only, oracle, oracle-d2]
  nee: "off"
