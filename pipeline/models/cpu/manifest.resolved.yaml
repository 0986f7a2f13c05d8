name: cpu-pilot
seed: 4242
render:
  variant: llvm_ad_rgb
  max_depth: 6
  rays_per_batch: 1048576
runner:
  workers: null
  tasks_per_worker: 4
  device: cpu
hierarchy:
  tile_size: 25
  initial_depth: 1
  max_depth: 2
  max_samples_per_block: 16
  max_actions: 40
scenegen:
  image_width: 128
  image_height: 128
  preview_spp: 8
  max_tries: 6
  black_threshold: 1.0e-06
  randomize:
    camera:
      position_jitter: 0.05
      target_jitter: 0.05
      fov: null
    lights:
      intensity_log10:
      - -1.0
      - 1.0
      temperature_k:
      - 2700.0
      - 9000.0
      position_jitter: 0.02
      size_scale:
      - 0.7
      - 1.5
      env_rotation: true
      sun_rotation_deg: 15.0
    materials:
      albedo_jitter: 0.25
      albedo_range:
      - 0.02
      - 0.9
      roughness:
      - 0.02
      - 0.5
      swap_probability: 0.2
    textures:
      patterns:
      - checker
      - stripes
      - bricks
      - noise
      - wood
      size: 256
      add_probability: 0.0
  scenes:
  - base: slit-room
    name: null
    variants: 3
    randomize: null
    allow_missing_textures: false
  - base: half-open-door
    name: null
    variants: 3
    randomize: null
    allow_missing_textures: false
  - base: sunlit-opening
    name: null
    variants: 3
    randomize: null
    allow_missing_textures: false
  - base: shaded-lamp
    name: null
    variants: 3
    randomize: null
    allow_missing_textures: false
  - base: cove-light
    name: null
    variants: 3
    randomize: null
    allow_missing_textures: false
  - base: skylight
    name: null
    variants: 3
    randomize: null
    allow_missing_textures: false
  - base: cave-tunnel
    name: null
    variants: 3
    randomize: null
    allow_missing_textures: false
  - base: stairs
    name: null
    variants: 3
    randomize: null
    allow_missing_textures: false
  - base: shelves
    name: null
    variants: 3
    randomize: null
    allow_missing_textures: false
  - base: table-chairs
    name: null
    variants: 3
    randomize: null
    allow_missing_textures: false
  - base: pillar-hall
    name: null
    variants: 3
    randomize: null
    allow_missing_textures: false
  - base: box-clutter
    name: null
    variants: 3
    randomize: null
    allow_missing_textures: false
  - base: tiny-sphere-light
    name: null
    variants: 3
    randomize: null
    allow_missing_textures: false
  - base: tiny-lights
    name: null
    variants: 3
    randomize: null
    allow_missing_textures: false
  - base: spot-stage
    name: null
    variants: 3
    randomize: null
    allow_missing_textures: false
  - base: lantern-slats
    name: null
    variants: 3
    randomize: null
    allow_missing_textures: false
  - base: sunny-objects
    name: null
    variants: 3
    randomize: null
    allow_missing_textures: false
  - base: courtyard
    name: null
    variants: 3
    randomize: null
    allow_missing_textures: false
  - base: street-canyon
    name: null
    variants: 3
    randomize: null
    allow_missing_textures: false
  - base: pergola
    name: null
    variants: 3
    randomize: null
    allow_missing_textures: false
  - base: glossy-corridor
    name: null
    variants: 3
    randomize: null
    allow_missing_textures: false
  - base: textured-room
    name: null
    variants: 3
    randomize: null
    allow_missing_textures: false
  - base: metal-objects
    name: null
    variants: 3
    randomize: null
    allow_missing_textures: false
  - base: mirror-alcove
    name: null
    variants: 3
    randomize: null
    allow_missing_textures: false
  - base: glass-objects
    name: null
    variants: 3
    randomize: null
    allow_missing_textures: false
  - base: glass-window
    name: null
    variants: 3
    randomize: null
    allow_missing_textures: false
  - base: box-room
    name: null
    variants: 3
    randomize: null
    allow_missing_textures: false
  - base: sphere-on-plane
    name: null
    variants: 3
    randomize: null
    allow_missing_textures: false
groundtruth:
  crop_size: 25
  crops_per_variant: 3
  feature_spp: 8
  max_chain: 8
  gt_resolution: 64
  gt_samples_per_cell: 2
  samples_per_block:
  - 1
  - 2
  - 4
  - 8
  - 16
  block_depths:
  - 1
  - 2
  parents_per_tile: 8
  parent_uniform_fraction: 0.25
  splits:
    train: []
    validation:
    - cove-light
    test:
    - slit-room
    - stairs
  second_gt:
  - validation
  - test
  min_gt_samples_per_block: 32
  store: log-half
networks:
  r:
    image_layers: 4
    image_kernels: 48
    image_kernel_size: 5
    block_features: 8
    direction_layers: 2
    direction_kernels: 32
    direction_kernel_size: 3
    learning_rate: 0.0001
    output: conserving
    integral_kernel: 9
    integral_layers: 3
    integral_kernels: 32
    count_exponent: 0.0
    spread_level: 64.0
  q:
    conv_layers: 2
    conv_kernels: 50
    conv_kernel_size: 3
    fc_widths:
    - 64
    - 32
    gamma: 0.5
    epsilon: 0.01
    learning_rate: 0.0001
train_r:
  networks:
  - image-direction
  steps: 3000
  batch_size: 8
  inputs:
  - paper
  loss: score-l2
  clip_grad_norm: null
  parent_weight: 1.0
  augment: true
  dark_stripes: 0.0
  spb_weight_exponent: 1.0
  prior_samples:
  - 2.0
  - 8.0
  - 32.0
  blend_steps: 0
  blend_hidden: 16
  blend_learning_rate: 0.001
  blend_context: true
  checkpoint_every: 500
  keep_best: true
  log_every: 50
  cached_crops: 256
  threads: 2
train_q:
  r_network: image-direction
  pretrain_crops: 40
  states_per_crop: 4
  walk_steps: 24
  blocks_per_state: 6
  pretrain_steps: 3000
  batch_size: 16
  finetune_episodes: 8
  replay_size: 2048
  train_per_action: 4
  heldout_crops: 10
  stop_fraction: 0.0002
  checkpoint_every: 250
  log_every: 25
  threads: null
eval:
  scenes: []
  width: 96
  height: null
  max_depth: null
  reference_spp: 4096
  budgets:
  - 10.0
  - 30.0
  - 60.0
  methods:
  - pt
  - sdtree
  - oracle-d1
  - oracle-d2
  - oracle-d3
  - samples
  nee: 'on'
  checkpoint: null
  ours_max_fraction: 0.25
  r_only_spb: 16
  oidn_aux_spp: 8
  oracle_spl: 2
  samples_depth: 2
  samples_spl: 2
  alpha_max: 0.8
  alpha_z: 0.0
  guide_target: T
  guide_frame: vertex
  gate: true
  test_block: 8
  test_alpha: 0.01
  test_luminance: false
  test_floor: true
  repeats: 5
  allow_missing_textures: false
