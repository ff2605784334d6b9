# scenegrasp check labels: the independent physics check of an object set's grasp labels.
# A floating Panda hand (pybullet, DIRECT) closes at sampled labelled grasps, lifts and shakes;
# the table gives per category the share of labelled positives that hold and negatives that fail.
#
#   scenegrasp check labels root=data/generated/objects/demo positives_per_category=50
#
# Writes physics_check.md and physics_check.json to out_dir (default: the run folder).
defaults:
  - paths: default
  - physics: default
  - hydra: default
  - _self_

task_name: check_labels

root: ${paths.data_dir}/generated/objects/demo  # an out_dir of `scenegrasp generate objects`
split: train
categories: null             # null = every category in the set
positives_per_category: 50
negatives_per_category: 50
grasps_per_task: 10          # grasps simulated per sampled object-scale
workers: 2
seed: 0
out_dir: ${hydra:runtime.output_dir}
