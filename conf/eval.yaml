# scenegrasp eval: score a prediction set on a NOCS-layout split; the paper's Tables I-III as
# Markdown and CSV (ours beside the paper's numbers) and the plots (pose_map.png: AP against
# IoU / rotation / translation thresholds like the paper's Fig. 5; success_coverage.png).
#
#   scenegrasp eval predictions=<predictions.npz> root=data/generated/scenes/default split=test
#   scenegrasp eval predictions=oracle oracle.rotation_deg=5      # perturbed ground truth
#   scenegrasp eval predictions=stage1 stage1.checkpoint=<stage-1 ckpt>   # stage 1 in the scene
#   scenegrasp eval predictions=<file> root=<NOCS> split=Real/test flavour=real pose.legacy_iou=true
#   scenegrasp eval predictions=<file> root=<root> split=test track_run=<stage-2 run folder>
#   scenegrasp eval run_dir=<stage-2 run folder> [checkpoint=last] [track_run=<same folder>]
defaults:
  - paths: default
  - hydra: default
  - refine: default          # with run_dir: the prediction's depth refinement (conf/refine/)
  - grasp_filter: default    # grasps hitting the observed depth dropped (conf/grasp_filter/)
  - _self_

task_name: eval

predictions: oracle        # a prediction .npz (scenegrasp.predictions), "oracle" or "stage1"
run_dir: null              # a stage-2 run folder instead: its checkpoint predicts <its data.root>/<split> first
checkpoint: best           # with run_dir: best (metrics.json) | last | a path relative to the run
method_name: null          # the name in the tables (default: the file's meta "method")
root: ${paths.data_dir}/generated/scenes/default
split: test
flavour: auto              # auto | ours | camera | real
obj_models: null           # null: <root>/obj_models
max_frames: null
min_visible_pixels: 1      # GT objects with fewer visible pixels are not counted
out_dir: null              # null: the run folder
# A training run folder (one with config.yaml, as written by `scenegrasp train ...`): the tables,
# the two plots and the headline metrics are also logged, under eval/<split>, to that run's
# trackers (its own `logger` config): W&B continues the same run (same id, resume="allow",
# offline unless that config says otherwise), TensorBoard writes into the run's TensorBoard
# folder (its latest version_*), CSV gets nothing (this folder holds the CSV / Markdown tables).
# A folder without config.yaml is an error (raised before evaluating). W&B offline: the eval
# is a second offline-run folder with the same run id beside the training one (wandb offline
# cannot append to a run); online it continues the run.
track_run: null

pose:                      # scenegrasp.metrics.pose_map.PoseEvalConfig
  legacy_iou: false        # true: the public NOCS/DeformNet IoU (to compare with published numbers)
  symmetric_step_deg: 5.0
  use_matches_for_pose: true
  pose_iou_gate: 0.1

shape:
  n_gt_points: 2048        # samples of the GT mesh per object

grasps:
  enabled: true            # needs the frames' _grasps.npz (ours)
  table: auto              # auto | frame | fit | none (how the table of the GT scene is found)
  sdf_resolution: 64

physics:                   # pybullet check of the top predicted grasps (slow: off by default)
  enabled: false
  max_frames: 20
  max_per_frame: 20
  workers: 2

oracle:                    # scenegrasp.evaluation.oracle.OracleConfig (predictions=oracle)
  rotation_deg: 0.0
  translation_cm: 0.0
  scale_rel: 0.0
  shape_noise: 0.0
  grasp_cm: 0.0
  random_scores: false
  n_points: 1024
  min_visible_pixels: ${min_visible_pixels}
  seed: 0

stage1:                    # predictions=stage1: scenegrasp.evaluation.stage1_in_scene
  checkpoint: null         # the stage-1 checkpoint (required)
  embeddings: null         # null: <root>/embeddings.npz (scenegrasp embed objects)
