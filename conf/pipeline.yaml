# scenegrasp pipeline: the README's main job. Everything on the embedded default data, into one
# folder: objects -> scenes -> stage 1 -> embeddings -> stage 2 -> test-split predictions ->
# the paper's tables -> one predicted test frame (overlay, 3D scene) -> ONNX export.
#
#   scenegrasp pipeline                      # ~20 min on 2 CPU cores; outputs/pipeline/summary.md
#   scenegrasp pipeline fresh=true           # start over (generated data is reused)
#   scenegrasp pipeline 'extra.stage2=["trainer.max_epochs=30"]'   # quotes: the item has '='
#
# A killed pipeline continues with the same command (finished steps are skipped). Each step is
# a plain scenegrasp command (logged, and kept in pipeline.json); see scenegrasp/tasks/pipeline.py.
defaults:
  - paths: default
  - hydra: default
  - _self_

task_name: pipeline

out_dir: ${paths.log_dir}/pipeline
objects_preset: pipeline              # conf/objects
scenes_preset: pipeline               # conf/scenes
objects_root: ${paths.data_dir}/generated/objects/${objects_preset}
scenes_root: ${paths.data_dir}/generated/scenes/${scenes_preset}
stage1_experiment: pipeline_stage1    # conf/experiment
stage2_experiment: pipeline_stage2
test_split: test
physics: false                        # the pybullet grasp check in eval (minutes more)
export_onnx: true                     # the ONNX export step (needs the onnx extra); false skips it
fresh: false
skip: []                              # steps not to run, e.g. [objects] for an existing object set
# extra overrides per step (lists of "key=value" strings)
extra:
  objects: []
  scenes: []
  stage1: []
  embed: []
  stage2: []
  predict: []
  eval: []
  frame: []
  onnx: []
