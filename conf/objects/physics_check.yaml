# The object set behind the physics table of experiments/README.md: 12 instances per category, 4 scales each,
# train split only (experiments/physics_check_labels.sh).
defaults:
  - default
  - _self_

instances:
  train: 12
  val: 0
  test: 0
scales_per_instance: 4
distractors:
  train: 0
  val: 0
  test: 0
