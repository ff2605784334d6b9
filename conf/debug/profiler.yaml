# @package _global_
# Where the time goes: Lightning's SimpleProfiler over a short run (20 training batches, 5 of
# validation and test), its report (calls, mean and total time of every hook: training_step,
# backward, optimizer_step, the data loader's next, ...) written to
# <run dir>/profile/fit-profile.txt and test-profile.txt.
#   scenegrasp train shapegrasp experiment=stage1_cpu debug=profiler
# Operator-level detail (a Chrome/Perfetto trace per stage, same folder):
#   ... debug=profiler trainer.profiler._target_=lightning.pytorch.profilers.PyTorchProfiler \
#       ~trainer.profiler.extended
defaults:
  - default

trainer:
  max_epochs: 1
  limit_train_batches: 20
  limit_val_batches: 5
  limit_test_batches: 5
  detect_anomaly: false        # anomaly detection slows every op: it would distort the profile
  profiler:
    _target_: lightning.pytorch.profilers.SimpleProfiler
    dirpath: ${paths.output_dir}/profile
    filename: profile
    extended: true             # also the time between hooks (the data loader's share)
