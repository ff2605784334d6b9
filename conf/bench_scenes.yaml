# scenegrasp bench scenes: fully labelled frames per second of `generate scenes` (640x480 by
# default), measured on a real generation run into the run folder (deleted afterwards unless
# keep_output=true). Reports timings, asserts none.
#
#   scenegrasp bench scenes --json scenes.json
#   scenegrasp bench scenes workers=1 scenes.config.appearance.shadows=false
defaults:
  - paths: default
  - scenes: default
  - hydra: default
  - _self_

task_name: bench_scenes

objects_root: ${paths.data_dir}/generated/objects/default
out_dir: null             # set by the bench (a scratch folder of the run)
scenes_to_time: 24        # scenes of the timed run (x scenes.config.frames_per_scene frames)
seed: 0
workers: null             # null: every CPU
start_method: spawn
threads_per_worker: 1
overwrite: true
progress_interval: 5.0
keep_output: false
