# The paper's settings (Huo et al. 2020, sections 4-6): ~20 base scenes randomized to ~300 variants,
# samples per block (1, 2, 4, 8, 16), block depths 1..5 (16^1 .. 16^5 blocks), 256 x 256 GT fields,
# 25 x 25 tiles, the paper's network sizes. Fields are documented in pipeline/manifest/schema.py.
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

scenegen:
  base_scenes: 20           # section 6.1
  variants_per_scene: 15    # ~300 variants
  image_width: 256
  image_height: 256

groundtruth:
  gt_resolution: 256        # 256 x 256 per pixel (depth 4)
  samples_per_block: [1, 2, 4, 8, 16]
  block_depths: [1, 2, 3, 4, 5]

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
