# The paper's stress case for the learned method: a small bright light in a closed room, NEE off
# (tiny-sphere-light: a 1 cm sphere light at 1e4 W/m^2/sr). Its base scene is one of the cpu
# checkpoint's training base scenes (other views and materials): in distribution, not held out.
# Fields are documented in pipeline/manifest/schema.py.
name: learned-small-light
seed: 13

render:
  variant: llvm_ad_rgb
  max_depth: 8

scenegen:
  image_width: 64
  image_height: 64
  preview_spp: 16
  scenes:
    - {base: tiny-sphere-light, variants: 0}

groundtruth:                # this manifest trains nothing; the cpu checkpoint did see the base
  splits:
    test: [tiny-sphere-light]

eval:
  scenes: [tiny-sphere-light.base]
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
