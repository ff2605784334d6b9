# @package _global_
# Hyper-parameter search for stage 1 with Optuna (pip install hydra-optuna-sweeper, or
# scenegrasp[sweep]): TPE over the learning rate, the grasp weight, the Chamfer gate and top-k,
# minimising the best val/chamfer of each trial (optimized_metric: the task's result converts to
# it, see training/train.py). Runs as a sweep without -m (hydra.mode: MULTIRUN):
#   scenegrasp train shapegrasp hparams_search=stage1_optuna experiment=stage1_cpu
#   scenegrasp train shapegrasp hparams_search=stage1_optuna experiment=stage1_tiny \
#       hydra.sweeper.n_trials=2                                   # a smoke test, seconds
# Trials run through the launcher (default: one after another; hydra/launcher=parallel with
# hydra.sweeper.n_jobs=2 runs two at once). Results: <sweep dir>/optimization_results.yaml (best
# parameters and value) and each trial's run folder <sweep dir>/<trial number>/ (metrics.json
# records the optimised value). Another metric: optimized_metric=test/gs_ap
# hydra.sweeper.direction=maximize. storage=sqlite:///<file>.db keeps the study across runs.
defaults:
  - override /hydra/sweeper: optuna
  - override /hydra/sweeper/sampler: tpe

optimized_metric: val/chamfer

hydra:
  mode: MULTIRUN
  sweeper:
    storage: null
    study_name: stage1
    n_jobs: 1                  # trials per batch (run in parallel by a parallel launcher)
    direction: minimize
    n_trials: 20
    sampler:
      seed: ${seed}
      n_startup_trials: 8      # random trials before TPE models the results
    params:
      model.optimizer.lr: tag(log, interval(1e-4, 2e-3))
      loss.lambda_grasp: tag(log, interval(5e-4, 2e-2))
      loss.theta_chamfer: choice(0.0014, 0.0028, 0.0056)
      loss.top_k: choice(64, 128, 256)
