# @package _global_
# Hyper-parameter search for stage 2 with Optuna (as stage1_optuna.yaml): the learning rate and
# the heatmap / embedding / pose weights, minimising the best val/loss of each trial. Note that
# the loss weights change the monitored quantity itself; to compare trials on detection quality
# use optimized_metric=val/10deg10cm hydra.sweeper.direction=maximize with model.val_pose_map=true.
#   scenegrasp train scenegrasp hparams_search=stage2_optuna experiment=stage2_cpu
defaults:
  - override /hydra/sweeper: optuna
  - override /hydra/sweeper/sampler: tpe

optimized_metric: val/loss

hydra:
  mode: MULTIRUN
  sweeper:
    storage: null
    study_name: stage2
    n_jobs: 1
    direction: minimize
    n_trials: 12
    sampler:
      seed: ${seed}
      n_startup_trials: 6
    params:
      model.optimizer.lr: tag(log, interval(1e-4, 2e-3))
      loss.heatmap_weight: choice(30.0, 100.0, 300.0)
      loss.embedding_weight: tag(log, interval(0.03, 1.0))
      loss.pose_weight: tag(log, interval(0.03, 1.0))
