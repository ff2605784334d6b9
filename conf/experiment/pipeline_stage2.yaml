# @package _global_
# Stage 2 of `scenegrasp pipeline`: the fast network preset on the demo scenes (scenes=demo,
# 180 training frames at 320x256), about 8 min on 2 CPU cores; validation with pose mAP.
data:
  root: ${paths.data_dir}/generated/scenes/demo
  embeddings_path: ${data.root}/embeddings.npz
  test_split: test
  batch_size: 8
  num_workers: 1

model:
  optimizer:
    lr: 1.0e-3
  scheduler:
    warmup_epochs: 1
  val_pose_map: true

trainer:
  accelerator: cpu
  max_epochs: 14
  max_time: "00:00:10:00"
  log_every_n_steps: 5
  num_sanity_val_steps: 0

callbacks:
  progress_bar:
    refresh_rate: 0
