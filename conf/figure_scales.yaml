# scenegrasp figure scales: one object decoded by a trained stage-1 checkpoint at several metric
# scales, points coloured by predicted grasp success (the paper's Fig. 4), as a PNG.
#
#   scenegrasp figure scales checkpoint=<run>/checkpoints/last.ckpt category=mug out=mug.png
defaults:
  - paths: default
  - hydra: default
  - _self_

task_name: figure_scales

checkpoint: null
objects_root: ${paths.data_dir}/generated/objects/default
split: test
category: mug
index: 0                 # which instance of the category (sorted by id)
n_scales: 4
scales: null             # null: evenly over the category's scale range
n_grasps: 5
threshold: 0.5           # grasp-success probability drawn green
seed: 0
out: null                # null: <run folder>/scale_figure.png
