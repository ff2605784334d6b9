# Weights & Biases, OFFLINE by default: the run is written to <run dir>/wandb/offline-run-*
# and nothing goes over the network; upload it later with `wandb sync <run dir>/wandb/offline-run-*`.
# Logged: the resolved config (as the run config and the file config.yaml), every metric, after
# the test the scale figure (figures/scale_figure), the test table per category (tables/test)
# and run/* summary keys. A task that raises finishes the run with exit code 1 (failed).
# `scenegrasp eval ... track_run=<run dir>` continues the run (same id) with the eval's Tables
# I-III (eval/<split>/table_*), its plots (eval/<split>/pose_map, success_coverage) and metrics
# (eval/<split>/* summary keys).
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
