# @package _global_
# Stage 2 on a 2-core CPU: the `fast` network preset on the default generated scene set
# (rendered at 640x480, scenes=default) with embedding targets from a trained stage-1 model.
#   scenegrasp generate scenes                                       # data/generated/scenes/default
#   scenegrasp embed objects checkpoint=<stage-1 best ckpt> root=data/generated/scenes/default
#   scenegrasp train scenegrasp experiment=stage2_cpu
#
# The frames are resampled into a half-size virtual camera (data.camera: f / 2, 320x256, the
# 640x480 view with 8 empty rows above and below), which gives ~4x the steps of 640x480 in the
# same time; the checkpoint records that camera and the predictor resamples any image into it.
# Time: 1.0 s per step of 8 frames on 2 unshared cores (36 epochs of 125 steps ~ 1 h 30 min with
# validation); max_time caps the run at 1 h 45 min (the recipe's 2 h less testing), max_epochs
# sets the learning-rate decay. On 2 idle cores it fits all 36 epochs in 1 h 39 min
# (experiments/results/stage2_cpu/wall_clock.txt); on a shared machine the cap ends it earlier.
# Resume a killed run with hydra.run.dir=<run folder>. The
# paper-quality run wants scene_net=paper trainer=gpu data.batch_size=64 data.camera=null
# trainer.max_epochs=<many>.
data:
  root: ${paths.data_dir}/generated/scenes/default
  embeddings_path: ${data.root}/embeddings.npz
  test_split: test
  camera: {fx: 288.75, fy: 288.75, cx: 159.5, cy: 127.5, width: 320, height: 256}
  batch_size: 8
  num_workers: 1             # one loader process: target making overlaps the step


model:
  optimizer:
    lr: 1.0e-3
  scheduler:
    warmup_epochs: 1.0
  val_pose_map: true

trainer:
  max_epochs: 36
  max_time: "00:01:45:00"
  log_every_n_steps: 10
  num_sanity_val_steps: 0
