# @package _global_
# Stage 2 of `scenegrasp pipeline`: the fast network preset on the demo scenes (scenes=demo,
# 450 training frames at 320x256), at most 11 min of fitting on 2 CPU cores; validation with
# pose mAP and the pose diagnostics. The budget is what `scenegrasp pipeline` can spend within
# its 30 min (install included); its learning curves (stage2/csv/metrics.csv) show that more
# steps and more scenes still help (experiments/README.md, stage 2).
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
    warmup_epochs: 1.0
  val_pose_map: true

trainer:
  accelerator: cpu
  max_epochs: 20
  max_time: "00:00:11:00"
  log_every_n_steps: 5
  num_sanity_val_steps: 0

callbacks:
  progress_bar:
    refresh_rate: 0
