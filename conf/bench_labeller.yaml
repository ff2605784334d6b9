# scenegrasp bench labeller: time the dense grasp labeller on one procedural object per category.
#
#   scenegrasp bench labeller --json labeller.json repeats=5
#   scenegrasp bench labeller -m labeller.n_points=512,2048 --json sweep.json
#
# Prints a table and writes bench.json (and config.yaml) to the run folder; --json PATH writes
# the same records (of every job of a sweep) to PATH too. Reports timings, asserts none.
defaults:
  - paths: default
  - labeller: default
  - hydra: default
  - _self_

task_name: bench_labeller

categories: [bottle, bowl, camera, can, laptop, mug]
seed: 0
scale: null              # metric scale (m); null = scale_quantile through each category's range
# 0.25: a scale at which most categories keep many graspable points (at the middle of the range,
# large bottles, cans and bowls are mostly too wide or too heavy, and the collision test, the
# costly part, has little to do: collision_tested_points shows the workload)
scale_quantile: 0.25
repeats: 5               # timings are medians over this many runs
scales_per_instance: 12  # for the amortised figure: the batch job labels each mesh at 12 scales
pin_one_core: true       # time on one CPU (Linux), as one worker of the batch job would run
