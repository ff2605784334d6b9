# <run dir>/tensorboard/ (tensorboard --logdir outputs/train_shapegrasp). A resumed run purges
# the events logged after its checkpoint.
tensorboard:
  _target_: lightning.pytorch.loggers.TensorBoardLogger
  save_dir: ${paths.output_dir}
  name: tensorboard
  version: ""
  log_graph: false
  default_hp_metric: false
  prefix: ""
