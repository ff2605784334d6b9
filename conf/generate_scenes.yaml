# scenegrasp generate scenes: synthetic RGB-D table-top scenes in the NOCS layout (color, depth
# in mm, mask, NOCS map, meta, plus our label and scene-grasp files), rendered on the CPU from
# a labelled object set (`scenegrasp generate objects` first).
#
#   scenegrasp generate scenes                      # scenes=default into data/generated/scenes/default
#   scenegrasp generate scenes scenes=tiny objects_root=data/generated/objects/tiny
#   scenegrasp generate scenes scenes.splits.train=1000 workers=8
#
# A rerun into the same out_dir resumes (finished scenes are kept); one with another config is
# refused unless overwrite=true. The NOCS reader (scenegrasp.nocs.root.NocsRoot) reads the result.
defaults:
  - paths: default
  - scenes: default
  - hydra: default
  - _self_

task_name: generate_scenes

objects_root: ${paths.data_dir}/generated/objects/default
out_dir: ${paths.data_dir}/generated/scenes/${hydra:runtime.choices.scenes}
seed: 0
# worker processes; null = every CPU this process may use; 0 = run in this process (debugging)
workers: null
start_method: spawn        # spawn | forkserver (fork is unsafe with embree threads)
threads_per_worker: 1
overwrite: false
progress_interval: 1.0     # seconds between progress-bar refreshes

contact_sheet:
  enabled: true
  split: test
  frames: 6
