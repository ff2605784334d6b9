# scenegrasp train scenegrasp: fit stage 2, SceneGrasp-Net (REFERENCE section 5), on a scene
# root with stage-2 targets, then test its best checkpoint.
#
#   scenegrasp generate scenes                                       # the data first
#   scenegrasp embed objects checkpoint=<stage-1 ckpt>               # embedding targets
#   scenegrasp train scenegrasp experiment=stage2_tiny data.root=<tiny root>   # seconds
#   scenegrasp train scenegrasp experiment=stage2_cpu                # the CPU-sized run
#   scenegrasp train scenegrasp experiment=finetune_real init_from=<CAMERA ckpt> data.root=<NOCS>
#   scenegrasp train scenegrasp scene_net=paper trainer=gpu data.batch_size=64   # the paper's
#
# Frame sizes: the network needs H and W divisible by 32 (its output stride) and the targets by
# data.target.stride (8): 640x480 and e.g. 160x128 work, 160x120 does not.
# The run folder (outputs/train_scenegrasp/runs/<time>/) gets config.yaml, checkpoints/ (best by
# val/loss and last.ckpt), csv/metrics.csv and metrics.json. Resume a killed run with the same
# command and hydra.run.dir=<old run folder>. See scenegrasp/training/train_scene.py.
defaults:
  - paths: default
  - hydra: default
  - data: scenes
  - scene_net: fast
  - scene_loss@loss: default   # the stage-2 loss group, at cfg.loss
  - trainer: default
  - logger: csv
  - callbacks: default
  # _self_ after the groups (its data / callbacks keys override theirs) and before the
  # experiment and debug presets (which may override this file's keys)
  - _self_
  - experiment: null
  - experiment/ablation: null   # a delta over the experiment (conf/experiment/ablation/)
  - hparams_search: null        # hparams_search=stage2_optuna
  - debug: null

task_name: train_scenegrasp

seed: 0
# last: resume from <run dir>/checkpoints/last.ckpt when it exists; null: start afresh; <path>
ckpt_path: last
# a stage-2 checkpoint whose network weights (only) start a new run (fine-tuning); null: none
init_from: null
# test the best checkpoint after fitting (needs data.test_split)
test: true
# the logged metric a sweeper optimises (as in train_shapegrasp.yaml); null: none
optimized_metric: null

# scenegrasp.models.scene_module.SceneGraspModule; the network comes from scene_net.config and
# the loss from the loss group (passed by the task)
model:
  _target_: scenegrasp.models.scene_module.SceneGraspModule
  # REFERENCE 5: Adam lr 6e-4, polynomial decay (power 0.9) after one warm-up epoch
  optimizer:
    _target_: torch.optim.Adam
    lr: 6.0e-4
    weight_decay: 0.0
  scheduler:
    _target_: scenegrasp.models.scene_module.WarmupPolynomialLR
    total_steps: null          # null: the trainer's estimated optimiser steps
    warmup_epochs: 1.0         # converted into steps, may be fractional (or give warmup_steps instead)
    power: 0.9
    warmup_start_factor: 0.001
    min_factor: 0.0
  scheduler_interval: step
  # NOCS pose mAP of the decoded detections in validation/test (val/iou50, val/10deg10cm, ...);
  # boxes are unit-diagonal cubes x scale (no shape decoding): IoU approximate, deg/cm exact
  val_pose_map: false
  decode:                      # scenegrasp.models.scene_net.decode.decode_batch
    threshold: 0.3             # held-out peaks of a short run sit at 0.3-0.5 (paper: 0.5)
    min_distance: 10
    max_peaks: 50
    centre_nms: 0.5            # same-class 3D centres closer than 0.5 x scale: one object
  shape_checkpoint: null       # a stage-1 checkpoint (for shape decoding; not used in training)

data:
  target:
    embedding_dim: ${scene_net.config.embedding_dim}

callbacks:
  model_checkpoint:
    monitor: val/loss          # callbacks/default monitors stage 1's val/chamfer
    mode: min
