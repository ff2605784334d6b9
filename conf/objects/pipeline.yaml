# The main job's object set (scenegrasp pipeline): 8 training instances per category, so stage 2
# sees more than the demo set's 4 shapes of each class (with 4 it over-fitted from its 8th
# epoch: training loss 7.0 -> 4.1, validation flat at 6.5-7.0), and 2 held-out test instances.
defaults:
  - default
  - _self_

instances:
  train: 8
  val: 1
  test: 2
scales_per_instance: 3
distractors:
  train: 2
  val: 0
  test: 0
