# The paper's settings (Huo et al. 2020, sections 4-6): 28 base scenes (paper: 20) randomized to
# ~300 variants, samples per block (1, 2, 4, 8, 16), block depths 1..5 (16^1 .. 16^5 blocks),
# 256 x 256 GT fields, 25 x 25 tiles, the paper's network sizes. Fields are documented in pipeline/manifest/schema.py.
name: paper
seed: 2020

render:
  variant: llvm_ad_rgb      # cuda_ad_rgb on a GPU machine (or --variant cuda_ad_rgb)
  max_depth: 8
  rays_per_batch: 1048576

runner:
  tasks_per_worker: 4       # workers: default = number of cores

hierarchy:
  tile_size: 25             # section 6.2
  initial_depth: 1          # 16 blocks, 1 sample per block
  max_depth: 5              # smallest block 2^-20 of the square
  max_samples_per_block: 16
  max_actions: 100

scenegen:                   # section 6.1: 20 scenes randomized to ~300
  image_width: 256
  image_height: 256
  preview_spp: 16
  max_tries: 8
  black_threshold: 1.0e-6
  randomize:                # views, lighting, materials and textures
    camera: {position_jitter: 0.06, target_jitter: 0.04, fov: [35.0, 65.0]}
    lights: {intensity_log10: [-1.0, 1.0], temperature_k: [2700.0, 9000.0],
             position_jitter: 0.02, size_scale: [0.6, 1.6], env_rotation: true,
             sun_rotation_deg: 15.0}
    materials: {albedo_jitter: 0.3, albedo_range: [0.03, 0.9], roughness: [0.02, 0.5],
                swap_probability: 0.2}
    textures: {size: 256, add_probability: 0.3}
  scenes:                   # 28 procedural base scenes x 11 variants = 308 variants
    - {base: slit-room, variants: 11}
    - {base: half-open-door, variants: 11}
    - {base: sunlit-opening, variants: 11}
    - {base: shaded-lamp, variants: 11}
    - {base: cove-light, variants: 11}
    - {base: skylight, variants: 11}
    - {base: cave-tunnel, variants: 11}
    - {base: stairs, variants: 11}
    - {base: shelves, variants: 11}
    - {base: table-chairs, variants: 11}
    - {base: pillar-hall, variants: 11}
    - {base: box-clutter, variants: 11}
    - {base: tiny-sphere-light, variants: 11}
    - {base: tiny-lights, variants: 11}
    - {base: spot-stage, variants: 11}
    - {base: lantern-slats, variants: 11}
    - {base: sunny-objects, variants: 11}
    - {base: courtyard, variants: 11}
    - {base: street-canyon, variants: 11}
    - {base: pergola, variants: 11}
    - {base: glossy-corridor, variants: 11}
    - {base: textured-room, variants: 11}
    - {base: metal-objects, variants: 11}
    - {base: mirror-alcove, variants: 11}
    - {base: glass-objects, variants: 11}
    - {base: glass-window, variants: 11}
    - {base: box-room, variants: 11}
    - {base: sphere-on-plane, variants: 11}

groundtruth:
  crop_size: 25             # one 25 x 25 tile per crop
  crops_per_variant: 2
  feature_spp: 8
  max_chain: 8
  gt_resolution: 256        # 256 x 256 per pixel (depth 4)
  gt_samples_per_cell: 2
  parents_per_tile: 16
  parent_uniform_fraction: 0.25
  store: log-half
  samples_per_block: [1, 2, 4, 8, 16]
  block_depths: [1, 2, 3, 4, 5]
  splits:                   # by base scene: one of each kind held out per split; the rest train
    validation: [cove-light, shelves, tiny-lights, street-canyon, glass-window]
    test: [slit-room, table-chairs, lantern-slats, pergola, mirror-alcove]

networks:
  r:                        # Fig. 5: image-direction network
    image_layers: 6
    image_kernels: 100
    image_kernel_size: 5
    block_features: 12
    direction_layers: 3
    direction_kernels: 50
    direction_kernel_size: 3
    learning_rate: 1.0e-4
  q:                        # Fig. 8 (the paper gives no widths for the fully connected part)
    conv_layers: 2
    conv_kernels: 50
    conv_kernel_size: 3
    fc_widths: [128, 64]
    gamma: 0.5
    epsilon: 0.01
    learning_rate: 1.0e-4
