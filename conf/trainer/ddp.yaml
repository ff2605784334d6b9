# Data-parallel training on several GPUs of one machine (data.batch_size is per process).
# ddp_spawn, not ddp: Lightning's `ddp` re-runs the script's command line for every process,
# and the `scenegrasp` CLI's argv (`scenegrasp train shapegrasp ...`) is not one it can re-run;
# ddp_spawn starts the processes from inside the task. For plain `ddp`, launch with torchrun:
#   torchrun --nproc_per_node=4 -m scenegrasp.cli train shapegrasp trainer=ddp \
#       trainer.strategy=ddp hydra.run.dir=outputs/train_shapegrasp/runs/ddp_1
defaults:
  - default
  - _self_

accelerator: gpu
devices: 4
num_nodes: 1
strategy: ddp_spawn
sync_batchnorm: false        # the auto-encoder has no BatchNorm
use_distributed_sampler: true
