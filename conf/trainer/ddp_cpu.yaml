# DDP on the CPU: 2 processes over gloo, to try data-parallel training (and a sweep of it)
# without GPUs. data.batch_size is per process. ddp_spawn starts fresh interpreters (a torch
# import each, ~10 s); trainer.strategy=ddp_fork forks this process instead (seconds; Linux and
# macOS, and only before any CUDA use).
#   scenegrasp train shapegrasp experiment=stage1_tiny trainer=ddp_cpu data.batch_size=2
defaults:
  - ddp
  - _self_

accelerator: cpu
devices: 2
strategy: ddp_spawn
