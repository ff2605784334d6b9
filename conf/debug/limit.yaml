# @package _global_
# A few batches per epoch, a few epochs: the whole loop (checkpoints, logs, resume) quickly.
defaults:
  - default

trainer:
  max_epochs: 3
  limit_train_batches: 3
  limit_val_batches: 2
  limit_test_batches: 2
  log_every_n_steps: 1
