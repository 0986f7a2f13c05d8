# The CPU manifest: a dataset and the image-direction R-network, on the paper's inputs and on
# the extended ones, sized for one 2-core machine (measured times in docs/train_r.md).
# Fields are documented in pipeline/manifest/schema.py; the sizing is in docs/train_r.md.
name: cpu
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
  max_depth: 3
  max_samples_per_block: 16
  max_actions: 40

scenegen:
  image_width: 128
  image_height: 128
  preview_spp: 8
  max_tries: 6
  black_threshold: 1.0e-6
  scenes:                   # 12 procedural base scenes x 8 variants x 3 crops = 288 crops
    - {base: half-open-door, variants: 8}
    - {base: sunlit-opening, variants: 8}
    - {base: shaded-lamp, variants: 8}
    - {base: cove-light, variants: 8}
    - {base: stairs, variants: 8}
    - {base: tiny-sphere-light, variants: 8}
    - {base: sunny-objects, variants: 8}
    - {base: textured-room, variants: 8}
    - {base: box-room, variants: 8}
    - {base: slit-room, variants: 8}
    - {base: table-chairs, variants: 8}   # thin legs and slats: dark gaps inside lit tiles
    - {base: shelves, variants: 8}        # crevices that see the light through narrow gaps

groundtruth:
  crop_size: 25             # one 25 x 25 tile per crop
  crops_per_variant: 3
  feature_spp: 8
  gt_resolution: 64         # depth 3: the deepest buffer's blocks are GT cells
  gt_samples_per_cell: 2
  samples_per_block: [1, 2, 4, 8, 16]
  block_depths: [1, 2, 3]
  parents_per_tile: 8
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
  inputs: [paper, extended]  # one task each, trained side by side on one core each
  steps: 14000
  batch_size: 8
  loss: level-l2            # an overestimate of a dark pixel costs in proportion (loss.py)
  dark_stripes: 1.0         # a dark stripe in every example (augment.py; 0.5 was worse)
  spb_weight_exponent: 1.0  # each example's loss times its spb over the batch mean (loss.py)
  prior_samples: [1, 2, 4, 8, 16, 32]  # shrink toward the samples, n0 chosen on validation
  # (16 for the extended inputs in the run of docs/train_r.md)
  blend_steps: 2000         # then a blend head on the frozen network, a candidate beside the
  # priors on validation (networks.blend; width 16, lr 1e-3): chosen for the paper inputs
  cached_crops: 256         # every train crop stays in memory (half precision, about 3 GB)
  threads: 1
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
