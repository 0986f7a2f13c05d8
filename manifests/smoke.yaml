# The smoke manifest: every stage of the pipeline at toy size, a few minutes on 2 cores.
# CI runs it (make smoke / make test). Fields are documented in pipeline/manifest/schema.py.
name: smoke
seed: 20201

render:
  variant: llvm_ad_rgb
  max_depth: 4
  rays_per_batch: 262144

runner:
  workers: 2
  tasks_per_worker: 4

hierarchy:
  tile_size: 8
  initial_depth: 1
  max_depth: 3
  max_samples_per_block: 4
  max_actions: 10

scenegen:
  image_width: 32
  image_height: 32
  preview_spp: 8
  max_tries: 4
  scenes:                   # 2 base scenes x 2 variants
    - {base: box-room, variants: 2}
    - {base: slit-room, variants: 2}

groundtruth:
  crop_size: 16
  crops_per_variant: 1
  feature_spp: 4
  gt_resolution: 64
  gt_samples_per_cell: 2
  samples_per_block: [1, 4]
  block_depths: [1, 2, 3]
  parents_per_tile: 8
  splits:                   # by base scene; eval's slit-room.v000 must not be trained on
    train: [box-room]
    validation: []
    test: [slit-room]

networks:
  r:
    image_layers: 2
    image_kernels: 16
    image_kernel_size: 3
    block_features: 4
    direction_layers: 1
    direction_kernels: 8
    direction_kernel_size: 3
    spread_level: 64        # as the cpu run: CI runs the firefly spreading end to end
  q:
    conv_layers: 1
    conv_kernels: 8
    conv_kernel_size: 3
    fc_widths: [16]

train_r:                    # every network of Fig. 7 on both input sets, tiny, seconds each
  inputs: [paper, extended]
  steps: 400
  batch_size: 4
  loss: score-l2            # as the cpu run trains
  spb_weight_exponent: 1.0  # as the cpu run (no validation split here: no prior)
  checkpoint_every: 100
  log_every: 20

train_q:                    # both phases, tiny: a minute
  pretrain_crops: 2
  states_per_crop: 1
  walk_steps: 4
  blocks_per_state: 3
  pretrain_steps: 60
  batch_size: 4
  finetune_episodes: 2
  replay_size: 64
  train_per_action: 1
  heldout_crops: 1
  checkpoint_every: 20
  log_every: 10

eval:                       # one tiny test scene, two short budgets, every method
  scenes: [slit-room.v000]
  width: 32
  reference_spp: 2048
  budgets: [2, 4]
  repeats: 2                # the comparison over repeats, at its smallest
