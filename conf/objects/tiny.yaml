# Smallest useful object set (seconds with labeller=fast): smoke tests and CI.
defaults:
  - default
  - _self_

categories: [mug, bowl]
instances:
  train: 2
  val: 1
  test: 1
scales_per_instance: 2
distractors:
  train: 1
  val: 0
  test: 0
