# Weights & Biases, OFFLINE by default: the run is written to <run dir>/wandb/offline-run-*
# and nothing goes over the network; upload it later with `wandb sync <run dir>/wandb/offline-run-*`.
# offline: null follows $WANDB_MODE (online / offline / disabled; offline when unset);
# logger.wandb.offline=false logs live. A resumed run continues the same W&B run: the id is
# derived from the run folder unless `id` is set.
wandb:
  _target_: lightning.pytorch.loggers.wandb.WandbLogger
  save_dir: ${paths.output_dir}
  offline: null
  project: scenegrasp
  name: ${task_name}
  id: null
  group: ""
  tags: []
  job_type: train
  log_model: false           # checkpoints stay in the run folder (offline cannot upload them)
  prefix: ""
