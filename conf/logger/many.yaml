# CSV, TensorBoard and W&B (offline) together.
defaults:
  - csv
  - tensorboard
  - wandb
