# <run dir>/csv/metrics.csv and hparams.yaml. A resumed run appends to the same file (the rows
# logged after its checkpoint are dropped first): scenegrasp.training.loggers.ResumableCSVLogger.
csv:
  _target_: scenegrasp.training.loggers.ResumableCSVLogger
  save_dir: ${paths.output_dir}
  name: csv
  version: ""                # no version_N sub-folder: one run folder, one log
  prefix: ""
  flush_logs_every_n_steps: 50
