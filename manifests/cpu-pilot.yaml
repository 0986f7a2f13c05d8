# The first 3 variants of every cpu.yaml scene, the same dataset settings: its scenegen and
# groundtruth tasks are cpu.yaml's own, so a cpu run into the same folder (--out) reuses them.
# A pilot of the conserving R-network: 25 x 3 x 3 = 225 train crops (docs/train_r.md).
name: cpu-pilot
seed: 4242

render:
  variant: llvm_ad_rgb
  max_depth: 6
  rays_per_batch: 1048576

runner:
  tasks_per_worker: 4

hierarchy:
  tile_size: 25
  initial_depth: 1
  max_depth: 2              # the deepest depth whose GT blocks hold 32 samples (below)
  max_samples_per_block: 16
  max_actions: 40

scenegen:
  image_width: 128
  image_height: 128
  preview_spp: 8
  max_tries: 6
  black_threshold: 1.0e-6
  scenes:                   # every base scene; 25 of them train (3 held out in the splits)
    - {base: slit-room, variants: 3}
    - {base: half-open-door, variants: 3}
    - {base: sunlit-opening, variants: 3}
    - {base: shaded-lamp, variants: 3}
    - {base: cove-light, variants: 3}
    - {base: skylight, variants: 3}
    - {base: cave-tunnel, variants: 3}
    - {base: stairs, variants: 3}
    - {base: shelves, variants: 3}
    - {base: table-chairs, variants: 3}
    - {base: pillar-hall, variants: 3}
    - {base: box-clutter, variants: 3}
    - {base: tiny-sphere-light, variants: 3}
    - {base: tiny-lights, variants: 3}
    - {base: spot-stage, variants: 3}
    - {base: lantern-slats, variants: 3}
    - {base: sunny-objects, variants: 3}
    - {base: courtyard, variants: 3}
    - {base: street-canyon, variants: 3}
    - {base: pergola, variants: 3}
    - {base: glossy-corridor, variants: 3}
    - {base: textured-room, variants: 3}
    - {base: metal-objects, variants: 3}
    - {base: mirror-alcove, variants: 3}
    - {base: glass-objects, variants: 3}
    - {base: glass-window, variants: 3}
    - {base: box-room, variants: 3}
    - {base: sphere-on-plane, variants: 3}

groundtruth:
  crop_size: 25             # one 25 x 25 tile per crop
  crops_per_variant: 3
  feature_spp: 8
  gt_resolution: 64         # 2 samples a cell: 512 GT samples a depth-1 block, 32 a depth-2
  gt_samples_per_cell: 2    # block (min_gt_samples_per_block); depth 3 would have 2
  samples_per_block: [1, 2, 4, 8, 16]
  block_depths: [1, 2]
  parents_per_tile: 8
  second_gt: [validation, test]  # the noise floor of the scores
  splits:
    validation: [cove-light]
    test: [slit-room, stairs]

networks:
  r:                        # Fig. 5's layout, narrower and shallower for the CPU
    image_layers: 4
    image_kernels: 48
    image_kernel_size: 5
    block_features: 8
    direction_layers: 2
    direction_kernels: 32
    direction_kernel_size: 3
    learning_rate: 1.0e-4
    output: conserving      # a geometry-only filter of the samples, reshaped: energy kept by
    # construction (networks.conserve)
    integral_kernel: 9       # the filter's window (pixels)
    integral_layers: 3
    integral_kernels: 32
    spread_level: 64         # a child mean above 64 x its tile's winsorized mean spreads its
    # excess over the tile, in the same direction (networks.conserve)

  q:                        # Fig. 8: 2 convs of 50 kernels 3 x 3, then per-pixel FC layers
    conv_layers: 2
    conv_kernels: 50
    conv_kernel_size: 3
    fc_widths: [64, 32]
    gamma: 0.5
    epsilon: 0.01
    learning_rate: 1.0e-4

train_r:
  networks: [image-direction]
  inputs: [paper]           # the network the learned methods use
  steps: 3000               # cpu.yaml's: the pilot of its training, with keep_best
  batch_size: 8
  loss: score-l2            # the evaluation's block error over the GT level (loss.py)
  parent_weight: 1.0        # the integral's own error beside the children's (loss.py)
  clip_grad_norm: null      # a clip that acts cuts exactly the bright targets
  dark_stripes: 0.0         # the kernel sees geometry only: a radiance-only stripe teaches it
  # nothing true (augment.py); flips and RGB permutations stay
  spb_weight_exponent: 1.0  # each example's loss times its spb over the batch mean (loss.py)
  prior_samples: [2, 8, 32] # shrink toward the samples, n0 chosen on validation
  blend_steps: 0            # the blend head weighs a child by its own noisy mean: dropped
  cached_crops: 256
  threads: 2
  checkpoint_every: 500
  log_every: 50

train_q:                    # on the paper-input network above (docs/train_q.md)
  r_network: image-direction
  pretrain_crops: 40        # 4 states x 6 blocks each: about 20 s a crop on 2 cores
  states_per_crop: 4
  walk_steps: 24
  blocks_per_state: 6
  pretrain_steps: 3000
  batch_size: 16
  finetune_episodes: 8      # Algorithm 1: 8 episodes of up to 40 actions
  replay_size: 2048
  train_per_action: 4
  heldout_crops: 10         # ranking and Fig. 10 on the test split (stairs, slit-room)
  checkpoint_every: 250
  log_every: 25
