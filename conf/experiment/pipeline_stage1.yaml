# @package _global_
# Stage 1 of `scenegrasp pipeline`: the paper's auto-encoder with N = 512 decoded points on the
# pipeline object set (144 training items), 33 epochs (297 steps), about 3 min on 2 CPU cores.
data:
  root: ${paths.data_dir}/generated/objects/pipeline
  batch_size: 16
  num_workers: 0
  n_points: 512

model:
  model_config:
    n_points: 512
    grasp_prior: category_scale   # grasp logits = category x scale prior + the learned residual
  optimizer:
    lr: 1.0e-3
  scheduler:
    step_size: 150           # steps
    gamma: 0.5
  scheduler_interval: step

loss:
  top_k: null                # BCE over all points (top-k miscalibrates: docs/stage1.md)

trainer:
  accelerator: cpu
  max_epochs: 33
  max_time: "00:00:08:00"    # a cap: 33 epochs (297 steps) take ~3 min on 2 unshared cores
  log_every_n_steps: 5

callbacks:
  progress_bar:
    refresh_rate: 0
