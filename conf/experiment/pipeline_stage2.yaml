# @package _global_
# Stage 2 of `scenegrasp pipeline`: the fast network preset on the pipeline scenes
# (scenes=pipeline, 1,200 training frames at 320x256), 7 epochs (1,050 steps, the learning rate
# decaying over all of them) inside an 11-min cap on 2 CPU cores; validation with pose mAP and the
# pose diagnostics. The budget is what `scenegrasp pipeline` can spend within its 30 min
# (install included). On the 450 frames of scenes=demo the same steps over-fitted from the 8th
# of 20 epochs (training loss 7.0 -> 4.1, validation flat at 6.5-7.0).
data:
  root: ${paths.data_dir}/generated/scenes/pipeline
  embeddings_path: ${data.root}/embeddings.npz
  test_split: test
  batch_size: 8
  num_workers: 1

model:
  optimizer:
    lr: 1.0e-3
  scheduler:
    warmup_epochs: 0.4        # 60 steps
  val_pose_map: true

trainer:
  accelerator: cpu
  max_epochs: 7
  max_time: "00:00:11:00"
  log_every_n_steps: 5
  num_sanity_val_steps: 0

callbacks:
  progress_bar:
    refresh_rate: 0
