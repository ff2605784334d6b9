# @package _global_
# Overfit the same few training batches: the loss must go to ~0 (a model/loss bug check).
defaults:
  - default

trainer:
  max_epochs: 30
  overfit_batches: 2
  log_every_n_steps: 1
