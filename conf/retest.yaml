# Re-evaluate a finished training run (stage 1 or 2) from its folder: the saved config.yaml
# and a checkpoint, into a new run folder (outputs/retest/runs/<time>/metrics.json).
#   scenegrasp retest run_dir=outputs/train_shapegrasp/runs/<time>
#   scenegrasp retest run_dir=<run> checkpoint=last
#   scenegrasp retest run_dir=<run> "overrides=['data.test_split=val','data.val_split=null']"
# See scenegrasp/tasks/retest.py.
defaults:
  - _self_
  - paths: default
  - hydra: default

task_name: retest

# the training run folder (holds config.yaml, checkpoints/, metrics.json)
run_dir: ???
# best (metrics.json's best_checkpoint) | last (checkpoints/last.ckpt) | <file>
checkpoint: best
# dot-list assignments over the saved config, quoted (= is Hydra syntax), e.g.
# ['data.root=<other root>'] or ['data.test_split=val','data.val_split=null'] or
# ['trainer.accelerator=gpu']; the test runs on one device unless these say otherwise
overrides: []
