# Scenes lit through narrow openings, the case path guiding is for (issue 5's "light through a
# narrow opening"): the base scenes only, and the eval stage's pt-against-sdtree table on them.
# Fields are documented in pipeline/manifest/schema.py. About 20 minutes on 2 cores.
name: indirect
seed: 5

render:
  variant: llvm_ad_rgb
  max_depth: 8

scenegen:
  image_width: 64
  image_height: 64
  preview_spp: 16
  scenes:
    - {base: slit-room, variants: 0}
    - {base: half-open-door, variants: 0}
    - {base: sunlit-opening, variants: 0}

groundtruth:                # no variants, so no crops; the eval scenes are test scenes
  splits:
    test: [slit-room, half-open-door, sunlit-opening]

eval:
  scenes: [slit-room.base, half-open-door.base, sunlit-opening.base]
  width: 64
  reference_spp: 65536
  budgets: [15, 30]
  methods: [pt, sdtree]
  repeats: 3
