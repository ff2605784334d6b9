# <run dir>/tensorboard/ (tensorboard --logdir outputs/train_shapegrasp): metrics, hparams, and
# after the test the resolved config (text), the scale figure (image) and the test table (text).
# A resumed run purges the events logged after its checkpoint.
tensorboard:
  _target_: lightning.pytorch.loggers.TensorBoardLogger
  save_dir: ${paths.output_dir}
  name: tensorboard
  version: ""
  log_graph: false
  default_hp_metric: false
  prefix: ""
