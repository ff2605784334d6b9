# Checkpoints (best by val/chamfer, and last.ckpt for resuming), the LR and a progress bar.
model_checkpoint:
  _target_: lightning.pytorch.callbacks.ModelCheckpoint
  dirpath: ${paths.output_dir}/checkpoints
  filename: "epoch{epoch:03d}-step{step:06d}"
  monitor: val/chamfer       # squared Chamfer distance, canonical units (the loss's quantity)
  mode: min
  save_top_k: 1
  save_last: true            # checkpoints/last.ckpt after every validation: ckpt_path=last
  auto_insert_metric_name: false
  save_on_train_epoch_end: false
lr_monitor:
  _target_: lightning.pytorch.callbacks.LearningRateMonitor
  logging_interval: epoch    # logged as train/lr (the scheduler's name)
progress_bar:
  _target_: lightning.pytorch.callbacks.TQDMProgressBar
  refresh_rate: 10
checkpoint_on_signal:        # a preemption signal: last.ckpt after the current batch, then submitit requeues
  _target_: scenegrasp.training.callbacks.CheckpointOnSignal
  signals: [SIGUSR2]         # what submitit asks SLURM to send (conf/hydra/launcher/slurm.yaml)
