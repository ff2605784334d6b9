# @package _global_
# Stage 1 on a laptop-class CPU (2 cores) in at most one hour: the embedded default object set
# (objects=default: 6 categories x 50 train instances x 12 scales = 3600 training items, 360 val,
# 360 test) and the paper-sized network (N = 2048, E = 128, 43 M parameters).
#   scenegrasp generate objects                     # data/generated/objects/default, once
#   scenegrasp train shapegrasp experiment=stage1_cpu
#
# Why these numbers. Measured on the 2-core dev machine (shared with other jobs, so a little
# pessimistic): a training step costs ~0.22-0.29 s per item for batches of 16 to 64 (forward
# ~15 %, loss ~25 %, backward ~45 %, Adam over the 43 M parameters ~0.5-0.9 s per step): compute
# bound, batching buys almost nothing on a CPU. That is ~13-18 min per epoch of 3600 items, so
# an hour holds ~3-4 epochs, 12-15 k items. With the paper's batch of 128 that would be ~100
# updates: far too few. Batch 16 gives ~225 updates per epoch, ~750-900 in the budget, for the
# same compute (smaller batches would pay the per-step Adam cost too often); Adam at lr 5e-4
# (5x the paper's 1e-4, which is meant for a far longer run) makes use of them, halved every
# 300 steps (the paper's step decay, counted in steps because how many epochs fit the hour
# depends on the machine). max_time stops fitting at 50 min whatever the machine (validation
# included), which leaves time for the final test and the figure. A validation pass costs as
# much per item as training (~0.23 s: forward, loss and metrics), ~1.5 min for the 360 val
# items, so it runs once per epoch (~10 % of the time); last.ckpt and the best checkpoint are
# written then, so a killed run loses at most one epoch (resume: rerun with
# hydra.run.dir=<run folder>; a run that stopped at max_time needs trainer.max_time=null or a
# larger one to train on, since the elapsed time is restored). Expect the Chamfer distance to
# approach, not go far below, the grasp gate (theta_chamfer 0.0028) in this budget, so the
# grasp heads train late if at all: the paper-quality model needs trainer=gpu and the paper's
# schedule.
data:
  root: ${paths.data_dir}/generated/objects/default
  batch_size: 16
  num_workers: 0             # loading a 2048-point npz is ~1 ms: workers would only steal a core
  n_points: 2048

model:
  optimizer:
    lr: 5.0e-4
  scheduler:
    step_size: 300           # steps (scheduler_interval: step)
    gamma: 0.5
  scheduler_interval: step

trainer:
  accelerator: cpu
  max_epochs: 6
  max_time: "00:00:50:00"    # DD:HH:MM:SS
  check_val_every_n_epoch: 1
  log_every_n_steps: 10

callbacks:
  lr_monitor:
    logging_interval: step
