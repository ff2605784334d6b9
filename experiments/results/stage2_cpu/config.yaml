paths:
  root_dir: .
  data_dir: ./data
  log_dir: ./outputs
  output_dir: outputs/train_scenegrasp/stage2_cpu
data:
  _target_: scenegrasp.data.scene_data.SceneDataModule
  root: data/generated/scenes/default
  train_split: train
  val_split: val
  test_split: test
  flavour: auto
  obj_models: null
  embeddings_path: data/generated/scenes/default/embeddings.npz
  batch_size: 8
  num_workers: 1
  max_frames: null
  camera:
    fx: 288.75
    fy: 288.75
    cx: 159.5
    cy: 127.5
    width: 320
    height: 256
  seed: 0
  target:
    stride: 8
    heatmap_cov_factor: 0.8
    min_pixels: 20
    embedding_dim: 128
  augment:
    enabled: true
  depth_noise:
    enabled: true
scene_net:
  _target_: scenegrasp.models.scene_net.network.SceneGraspNet
  config:
    rgb_stem_channels: 16
    depth_stem_channels: 8
    depth_refine_channels: 0
    depth_refine_dilation: 5
    block: basic
    blocks_per_stage:
    - 1
    - 1
    - 2
    - 1
    stage_widths:
    - 16
    - 32
    - 64
    - 128
    bottleneck_widths:
    - 32
    - 64
    - 128
    - 256
    stride_in_1x1: true
    separable: false
    fpn_channels: 32
    dense_head_channels: 16
    cell_head_channels: 32
    dense_head_stride: 4
    shared_heads: true
    num_classes: 7
    embedding_dim: 128
    rotation: 9d
    pose_encoding: anchored
    scale_encoding: class_prior
    nocs_head: false
    nocs_pose: rotation
    embedding_start: mean
    depth_scale: 0.255
    rgb_mean:
    - 0.485
    - 0.456
    - 0.406
    rgb_std:
    - 0.229
    - 0.224
    - 0.225
    check_inputs: true
loss:
  heatmap_weight: 100.0
  heatmap_loss: mse
  embedding_weight: 1.0
  pose_weight: 10.0
  segmentation_weight: 1.0
  segmentation_balance: class
  depth_weight: 1.0
  depth_beta: 1.0
  depth_min: 0.0
  ignore_index: -100
  nocs_weight: 3.0
trainer:
  _target_: lightning.pytorch.Trainer
  default_root_dir: outputs/train_scenegrasp/stage2_cpu
  accelerator: auto
  devices: 1
  max_epochs: 36
  min_epochs: 1
  precision: 32-true
  gradient_clip_val: null
  log_every_n_steps: 10
  check_val_every_n_epoch: 1
  num_sanity_val_steps: 0
  deterministic: false
  benchmark: false
  enable_progress_bar: true
  max_time: 00:01:45:00
logger:
  csv:
    _target_: scenegrasp.training.loggers.ResumableCSVLogger
    save_dir: outputs/train_scenegrasp/stage2_cpu
    name: csv
    version: ''
    prefix: ''
    flush_logs_every_n_steps: 50
callbacks:
  model_checkpoint:
    _target_: lightning.pytorch.callbacks.ModelCheckpoint
    dirpath: outputs/train_scenegrasp/stage2_cpu/checkpoints
    filename: epoch{epoch:03d}-step{step:06d}
    monitor: val/loss
    mode: min
    save_top_k: 1
    save_last: true
    auto_insert_metric_name: false
    save_on_train_epoch_end: false
  lr_monitor:
    _target_: lightning.pytorch.callbacks.LearningRateMonitor
    logging_interval: epoch
  progress_bar:
    _target_: lightning.pytorch.callbacks.TQDMProgressBar
    refresh_rate: 10
  checkpoint_on_signal:
    _target_: scenegrasp.training.callbacks.CheckpointOnSignal
    signals:
    - SIGUSR2
task_name: train_scenegrasp
seed: 0
ckpt_path: last
init_from: null
test: true
optimized_metric: null
model:
  _target_: scenegrasp.models.scene_module.SceneGraspModule
  optimizer:
    _target_: torch.optim.Adam
    lr: 0.001
    weight_decay: 0.0
  scheduler:
    _target_: scenegrasp.models.scene_module.WarmupPolynomialLR
    total_steps: null
    warmup_epochs: 1
    power: 0.9
    warmup_start_factor: 0.001
    min_factor: 0.0
  scheduler_interval: step
  val_pose_map: true
  decode:
    threshold: 0.3
    min_distance: 10
    max_peaks: 50
    centre_nms: 0.5
  shape_checkpoint: <stage-1 ckpt>
