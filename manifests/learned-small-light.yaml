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
  width: 32
  reference_spp: 131072
  budgets: [20]
  repeats: 3
  methods: [pt, sdtree, ours, ours-r-only, oracle]
  nee: "off"
