#!/usr/bin/env bash
# The evaluation engine on the perturbed ground truth of 50 generated test frames: the numbers
# of experiments/README.md ("Evaluation engine: the oracle") (results in experiments/results/eval_oracle/<level>/).
#   bash experiments/eval_oracle.sh      # needs data/generated/objects/default
set -euo pipefail
root=data/generated/scenes/eval_test
scenegrasp generate scenes "scenes.splits={train: 0, val: 0, test: 10}" out_dir=$root
for level in "0 0 0 0" "5 2 0.01 1" "10 5 0.02 2"; do
  set -- $level
  scenegrasp eval root=$root out_dir=experiments/results/eval_oracle/rot$1_trans$2 \
    oracle.rotation_deg=$1 oracle.translation_cm=$2 oracle.shape_noise=$3 oracle.grasp_cm=$4 \
    oracle.random_scores=true
done
