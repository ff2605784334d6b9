# A few instances of every category, for looking at (preview.png) rather than training.
defaults:
  - default
  - _self_

instances:
  train: 4
  val: 1
  test: 1
scales_per_instance: 3
distractors:
  train: 2
  val: 0
  test: 0
