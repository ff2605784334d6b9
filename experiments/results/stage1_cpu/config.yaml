task_name: train_shapegrasp
seed: 0
ckpt_path: last
test: true
optimized_metric: null
scale_figure:
  enabled: true
  n_scales: 4
  scales: null
  n_grasps: 5
paths:
  root_dir: /work/main
  data_dir: /work/main/data
  log_dir: /work/main/outputs
  output_dir: /work/main/outputs/train_shapegrasp/runs/stage1_cpu_20261225_070012
data:
  _target_: scenegrasp.data.shape_grasp.ShapeGraspDataModule
  root: /work/main/data/generated/objects/default
  batch_size: 16
  num_workers: 0
  n_points: 1024
  categories: null
  train_split: train
  val_split: val
  test_split: test
  seed: 0
  augment: false
  pin_memory: false
  drop_last: false
model:
  _target_: scenegrasp.models.shape_grasp_module.ShapeGraspModule
  model_config:
    n_points: 1024
    embedding_dim: 128
    encoder_point_widths:
    - 64
    - 128
    encoder_global_widths:
    - 256
    - 1024
    decoder: mlp
    decoder_widths:
    - 512
    - 1024
    pointwise_width: 128
    grasp_offset: true
    grasp_prior: category_scale
    grasp_prior_bins: 4
    n_width_bins: 10
    max_width: 0.08
    use_scale: true
    scale_input: metres
    scale_reference: 0.3
    check_inputs: true
  optimizer:
    _target_: torch.optim.Adam
    lr: 0.0005
    weight_decay: 0.0
  scheduler:
    _target_: torch.optim.lr_scheduler.StepLR
    step_size: 900
    gamma: 0.5
  scheduler_interval: step
  metrics:
    nn_radius: 0.1
    gs_threshold: 0.5
loss:
  lambda_shape: 0.8
  lambda_grasp: 0.002
  lambda_gs: 1.0
  lambda_width: 1.0
  lambda_6dof: 10.0
  lambda_baseline: 1.0
  theta_chamfer: 0.0028
  gate: true
  nn_radius: 0.1
  top_k: null
  pos_weight: null
  d0: 0.1034
  max_width: 0.08
  n_width_bins: 10
  width_bin_weights: null
  baseline_sign_invariant: false
  gt_contact: gt
  detach_contact: true
  weight_6dof_by_gs: false
  pairing: pred_to_gt
  check_inputs: true
trainer:
  _target_: lightning.pytorch.Trainer
  default_root_dir: /work/main/outputs/train_shapegrasp/runs/stage1_cpu_20261225_070012
  accelerator: cpu
  devices: 1
  max_epochs: 30
  max_steps: -1
  min_epochs: 1
  precision: 32-true
  gradient_clip_val: null
  log_every_n_steps: 10
  check_val_every_n_epoch: 1
  val_check_interval: null
  num_sanity_val_steps: 2
  deterministic: false
  benchmark: false
  enable_progress_bar: true
  max_time: 00:00:50:00
logger:
  csv:
    _target_: scenegrasp.training.loggers.ResumableCSVLogger
    save_dir: /work/main/outputs/train_shapegrasp/runs/stage1_cpu_20261225_070012
    name: csv
    version: ''
    prefix: ''
    flush_logs_every_n_steps: 50
callbacks:
  model_checkpoint:
    _target_: lightning.pytorch.callbacks.ModelCheckpoint
    dirpath: /work/main/outputs/train_shapegrasp/runs/stage1_cpu_20261225_070012/checkpoints
    filename: epoch{epoch:03d}-step{step:06d}
    monitor: val/chamfer
    mode: min
    save_top_k: 1
    save_last: true
    auto_insert_metric_name: false
    save_on_train_epoch_end: false
  lr_monitor:
    _target_: lightning.pytorch.callbacks.LearningRateMonitor
    logging_interval: step
  progress_bar:
    _target_: lightning.pytorch.callbacks.TQDMProgressBar
    refresh_rate: 10
  checkpoint_on_signal:
    _target_: scenegrasp.training.callbacks.CheckpointOnSignal
    signals:
    - SIGUSR2
