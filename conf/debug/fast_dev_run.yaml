# @package _global_
# One training, validation and test batch, then stop (Lightning disables checkpoints and
# loggers; the test runs on the final weights).
defaults:
  - default

trainer:
  fast_dev_run: true
