# @package _global_
# Stage 2 on a 2-core CPU: the `fast` network preset on the default generated scene set
# (640x480, scenes=default) with embedding targets from a trained stage-1 model.
#   scenegrasp generate scenes                                       # data/generated/scenes/default
#   scenegrasp embed objects checkpoint=<stage-1 best ckpt> root=data/generated/scenes/default
#   scenegrasp train scenegrasp experiment=stage2_cpu
#
# Time: a batch of 8 at 640x480 took 3.1-3.3 s on 2 CPU cores (two 15-step probes), so an
# epoch (1000 frames) is ~7 min and the 8 epochs ~60 min with validation; max_time caps it at
# 80 min. experiments/stage2_cpu.sh runs it and records the wall clock. Resume a killed run
# with hydra.run.dir=<run folder>. The paper-quality run wants scene_net=paper trainer=gpu
# data.batch_size=64 trainer.max_epochs=<many>.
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
  max_epochs: 8
  max_time: "00:01:20:00"
  log_every_n_steps: 10
  num_sanity_val_steps: 0
