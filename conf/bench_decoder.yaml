# scenegrasp bench decoder: time the shape-grasp decoder on K objects in one batched call, the
# decode step of inference (randomly initialised, paper sizes; weights do not change the cost).
#
#   scenegrasp bench decoder --json decoder.json
#   scenegrasp bench decoder threads=null ks=[1,10,50]
#   scenegrasp bench decoder -m threads=1,2,4 --json threads.json
#
# Prints a table and writes bench.json (and config.yaml) to the run folder; --json PATH writes
# the same records (of every job of a sweep) to PATH too. Reports timings, asserts none.
defaults:
  - paths: default
  - hydra: default
  - _self_

task_name: bench_decoder

ks: [1, 5, 10, 20]   # objects decoded together in one batch
n_points: 2048       # N, points per decoded object (paper: 2048)
repeats: 20          # timings are medians over this many calls
warmup: 3            # untimed calls first
threads: 1           # torch intra-op threads; null = torch's default (all cores)
device: cpu          # or cuda / cuda:0
seed: 0              # of the random weights and inputs
