# Data-parallel training on several GPUs of one machine (data.batch_size is per process: the
# effective batch is devices x num_nodes x data.batch_size). The same config on more machines:
# trainer.num_nodes=N under SLURM (hydra/launcher=slurm with tasks_per_node = devices and
# trainer.strategy=ddp, see conf/hydra/launcher/slurm.yaml). trainer=ddp_cpu tries it on a CPU;
# tests/unit/training/test_ddp_equivalence.py checks 2 processes against 1 with the same
# effective batch (train/loss is averaged over the processes; val/test metrics are reduced).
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
