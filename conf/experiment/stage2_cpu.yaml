# @package _global_
# Stage 2 on a 2-core CPU: the `fast` network preset on the default generated scene set
# (640x480, scenes=default) with embedding targets from a trained stage-1 model.
#   scenegrasp generate scenes                                       # data/generated/scenes/default
#   scenegrasp embed objects checkpoint=<stage-1 best ckpt> root=data/generated/scenes/default
#   scenegrasp train scenegrasp experiment=stage2_cpu
#
# Expected time: NOT measured yet. Estimate: the fast preset costs 2.2 GFLOP per 640x480 frame
# forward, ~7 GFLOP with the backward; at the ~20-40 GFLOP/s a 2-core CPU sustains that is
# ~0.2-0.4 s per frame, plus ~50 ms of target making per frame. max_time caps fitting at
# 3 h whatever the machine; validation (with the pose mAP) runs every epoch. Resume a killed
# run with hydra.run.dir=<run folder>. The paper-quality run wants scene_net=paper trainer=gpu
# data.batch_size=64.
data:
  root: ${paths.data_dir}/generated/scenes/default
  embeddings_path: ${data.root}/embeddings.npz
  test_split: test
  batch_size: 8
  num_workers: 1             # one loader process: target making overlaps the step


model:
  optimizer:
    lr: 6.0e-4
  scheduler:
    warmup_epochs: 1
  val_pose_map: true

trainer:
  max_epochs: 20
  max_time: "00:03:00:00"
  log_every_n_steps: 10
  num_sanity_val_steps: 0
