# scenegrasp train shapegrasp: fit the stage-1 scale-based shape-grasp auto-encoder (REFERENCE
# section 4) on an object set, then test its best checkpoint.
#
#   scenegrasp generate objects objects=tiny labeller=fast          # the data first
#   scenegrasp train shapegrasp experiment=stage1_tiny               # seconds on a CPU
#   scenegrasp train shapegrasp experiment=stage1_cpu logger=many    # the 1-hour CPU run
#   scenegrasp train shapegrasp debug=fast_dev_run                   # one batch of each
#   scenegrasp train shapegrasp trainer=gpu data.batch_size=128      # the paper's batch
#   scenegrasp train shapegrasp experiment=stage1_cpu experiment/ablation=no_gate   # an ablation
#   scenegrasp train shapegrasp -m hydra/launcher=parallel experiment=stage1_tiny seed=0,1
#   scenegrasp train shapegrasp hparams_search=stage1_optuna experiment=stage1_cpu  # Optuna
#
# The run folder (outputs/train_shapegrasp/runs/<time>/) gets config.yaml, checkpoints/ (best by
# val/chamfer and last.ckpt), csv/metrics.csv (train/*, val/*, test/*), metrics.json (test
# metrics of the best checkpoint) and scale_figure.png.
#
# Resume a killed run: the same command with its folder,
#   scenegrasp train shapegrasp experiment=stage1_cpu hydra.run.dir=<old run folder>
# (ckpt_path=last picks up <run folder>/checkpoints/last.ckpt; raise trainer.max_epochs to train
# on). See scenegrasp/training/train.py.
defaults:
  # _self_ first: an experiment (or debug) preset may override this file's keys (seed,
  # ckpt_path, scale_figure); listed last, this file would override the experiment instead.
  - _self_
  - paths: default
  - hydra: default
  - data: shapegrasp
  - model: shapegrasp
  - loss: shapegrasp
  - trainer: default
  - logger: csv
  - callbacks: default
  - experiment: null
  # a delta over the experiment (conf/experiment/ablation/): experiment/ablation=no_scale_input
  - experiment/ablation: null
  # an Optuna search (conf/hparams_search/): hparams_search=stage1_optuna
  - hparams_search: null
  - debug: null

task_name: train_shapegrasp

# lightning.seed_everything(seed, workers=True): weights, sampling, shuffling
seed: 0
# last: resume from <run dir>/checkpoints/last.ckpt when it exists (else start afresh);
# null: always start afresh; <path>: resume from that checkpoint
ckpt_path: last
# test the best checkpoint after fitting (metrics.json)
test: true
# the logged metric a sweeper optimises (hparams_search=stage1_optuna): float() of the task's
# result, recorded in metrics.json; the monitor key (val/chamfer) gives its best score, a test/
# key the tested checkpoint's value, any other key its last logged value. null: none
optimized_metric: null

# the paper's Fig. 4 for the first test object: decoded at n_scales scales spread over its
# category's scale range (or at `scales`, metres), points green/red by predicted grasp success
scale_figure:
  enabled: true
  n_scales: 4
  scales: null
  n_grasps: 5
