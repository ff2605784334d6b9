# @package _global_
# Stage 1 on a laptop-class CPU (2 cores) in at most one hour: the embedded default object set
# (objects=default: 6 categories x 50 train instances x 12 scales = 3600 training items, 360 val,
# 360 test) and the paper's network with N = 1024 points instead of 2048 (E = 128, encoder and
# decoder widths as in the paper; 22 M parameters instead of 43 M).
#   scenegrasp generate objects                     # data/generated/objects/default, once
#   scenegrasp train shapegrasp experiment=stage1_cpu
#
# Why these numbers. Measured on the 2-core dev machine (median of 5 steps, batch 16): a
# training step of the paper-sized network (N = 2048 points in and out) costs 176-224 ms per item,
# N = 1024 in and out 69-81 ms (experiments/stage1_step_cost.py): the encoder runs over N input
# points and the Chamfer / label-transfer terms are quadratic in N. Batching buys almost nothing
# on a CPU (compute bound). So N = 2048 fits only 3-4 epochs in the hour, too
# few for the grasp heads, which only train once the shape passes the Chamfer gate
# (theta_chamfer 0.0028); N = 1024 fits ~10-15 (9 in the measured run, other jobs sharing the
# machine). The grasp loss is the BCE over all points (the paper's top-k miscalibrates), and
# the grasp logits add the category x scale prior of the training labels. Batch 16 gives 225 updates per epoch; Adam at lr 5e-4 (5x the
# paper's 1e-4, which is meant for a far longer run), halved every 900 steps (the paper's step
# decay, counted in steps because how many epochs fit the hour depends on the machine).
# max_time stops fitting at 50 min whatever the machine (validation included), which leaves
# time for the final test and the figure. Validation runs once per epoch; last.ckpt and the
# best checkpoint are written then, so a killed run loses at most one epoch (resume: rerun
# with hydra.run.dir=<run folder>; a run that stopped at max_time needs trainer.max_time=null
# or a larger one to train on, since the elapsed time is restored). The paper-quality model
# (N = 2048, the paper's schedule) wants trainer=gpu.
data:
  root: ${paths.data_dir}/generated/objects/default
  batch_size: 16
  num_workers: 0             # loading a 2048-point npz is ~1 ms: workers would only steal a core
  n_points: 1024             # encoder input points (the labels hold 2048 per file)

model:
  model_config:
    n_points: 1024           # decoded points
    grasp_prior: category_scale   # grasp logits = category x scale prior + the learned residual
  optimizer:
    lr: 5.0e-4
  scheduler:
    step_size: 900           # steps (scheduler_interval: step)
    gamma: 0.5
  scheduler_interval: step

loss:
  top_k: null                # BCE over all points (top-k miscalibrates: docs/stage1.md)

trainer:
  accelerator: cpu
  max_epochs: 30
  max_time: "00:00:50:00"    # DD:HH:MM:SS
  check_val_every_n_epoch: 1
  log_every_n_steps: 10

callbacks:
  lr_monitor:
    logging_interval: step
