# scenegrasp bench eval: time the pose mAP (1,000 frames x 5 objects) and the analytic grasp
# check (grasps per second). Reports timings, asserts none.
#   scenegrasp bench eval --json experiments/results/bench_eval.json
defaults:
  - paths: default
  - hydra: default
  - _self_

task_name: bench_eval

n_frames: 1000
n_objects: 5
n_grasps: 20000
repeats: 3
seed: 0
