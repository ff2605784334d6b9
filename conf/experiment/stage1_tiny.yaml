# @package _global_
# Smoke test of stage 1: the `tiny` object preset (2 categories, 2 train / 1 val / 1 test
# instances, 2 scales) and a tiny network, 2 epochs: seconds on a CPU.
#   scenegrasp generate objects objects=tiny labeller=fast labeller.n_points=256
#   scenegrasp train shapegrasp experiment=stage1_tiny
data:
  root: ${paths.data_dir}/generated/objects/tiny
  batch_size: 4
  num_workers: 0
  n_points: 256

model:
  model_config:
    n_points: 256
    embedding_dim: 16
    encoder_point_widths: [16, 32]
    encoder_global_widths: [32, 64]
    decoder_widths: [64, 128]
  optimizer:
    lr: 1.0e-3
  scheduler:
    step_size: 1
    gamma: 0.5

loss:
  top_k: 64

trainer:
  max_epochs: 2
  log_every_n_steps: 1
  num_sanity_val_steps: 0

callbacks:
  progress_bar:
    refresh_rate: 0
