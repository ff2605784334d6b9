# scenegrasp generate objects: procedural meshes of the six NOCS categories with dense grasp
# labels at several metric scales (the stage-1 training data), in the NOCS obj_models layout.
#
#   scenegrasp generate objects objects=tiny labeller=fast workers=2
#   scenegrasp generate objects objects.categories=[mug,bowl] objects.instances.train=4
#
# out_dir gets obj_models/, grasp_labels/, manifest.json, config.yaml and preview.png. A rerun
# into the same out_dir resumes (finished instances are kept); one with a different config is
# refused unless overwrite=true.
defaults:
  - paths: default
  - objects: default
  - labeller: default
  - hydra: default
  - _self_

task_name: generate_objects

# one folder per objects preset, so that switching presets does not clash
out_dir: ${paths.data_dir}/generated/objects/${hydra:runtime.choices.objects}
# worker processes; null = every CPU this process may use; 0 = run in this process (debugging)
workers: null
# spawn | forkserver (fork is unsafe with embree/pybullet threads)
start_method: spawn
# OMP/MKL/OpenBLAS threads per worker process (the workers already use every core)
threads_per_worker: 1
# true: delete an object set made with another config in out_dir, then generate
overwrite: false
# also label the distractors (they are meshes only otherwise)
label_distractors: false

preview:
  enabled: true
  split: train
  per_category: 4       # instances per category (columns of the grid)
  scale: middle         # which of an instance's scales to show: smallest | middle | largest
