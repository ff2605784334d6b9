# @package _global_
# Smoke test of stage 2: a tiny scene root (the `tiny` scenes preset at 160x128: H and W must
# be multiples of 32, so not its default 160x120) and a tiny network, batch 2, 2 epochs:
# seconds on a CPU.
#   scenegrasp generate scenes scenes=tiny objects_root=<tiny objects> \
#       scenes.config.intrinsics.height=128 scenes.config.intrinsics.cy=63.5
#   scenegrasp train scenegrasp experiment=stage2_tiny data.root=<that scene root>
data:
  root: ${paths.data_dir}/generated/scenes/tiny
  test_split: test
  batch_size: 2
  num_workers: 0
  augment:
    enabled: false
  depth_noise: null

scene_net:
  config:
    rgb_stem_channels: 8
    depth_stem_channels: 4
    stage_widths: [8, 16, 16, 16]
    fpn_channels: 8
    dense_head_channels: 8
    cell_head_channels: 8
    embedding_dim: 16

model:
  optimizer:
    lr: 1.0e-3
  scheduler:
    warmup_epochs: 0.0
  decode:
    min_distance: 4

trainer:
  max_epochs: 2
  log_every_n_steps: 1
  num_sanity_val_steps: 0

callbacks:
  progress_bar:
    refresh_rate: 0
