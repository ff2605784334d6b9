#!/usr/bin/env bash
# The depth refinement on one trained stage-2 run: its last checkpoint predicts the test frames
# with `refine.mode=<mode>` (default translation), scored by `scenegrasp eval`
# into experiments/results/<study>/<name>_refine_<mode>, beside the run's unrefined results in
# experiments/results/<study>/<name> (experiments/stage2_variant.sh).
#   [ROOT=<scenes root>] bash experiments/stage2_refine.sh <study> <name> <stage-1 checkpoint> [mode]
set -euo pipefail
study=${1:?usage: stage2_refine.sh <study> <name> <stage-1 checkpoint> [mode]}
name=${2:?variant name}
stage1=$(realpath "${3:?stage-1 checkpoint}")
mode=${4:-translation}
root=${ROOT:-data/generated/scenes/default}
run=outputs/$study/$name
out=experiments/results/$study/${name}_refine_$mode
mkdir -p "$out"
# scored already, from this checkpoint: nothing to redo
[ "$out/metrics.json" -nt "$run/checkpoints/last.ckpt" ] && exit 0
OMP_NUM_THREADS=1 scenegrasp predict scene_checkpoint="$run/checkpoints/last.ckpt" \
  shape_checkpoint="$stage1" root="$root" split=test gs_threshold=0.0 refine.mode="$mode" \
  out_dir="$run/predict_test_refine_$mode"
OMP_NUM_THREADS=1 scenegrasp eval predictions="$run/predict_test_refine_$mode/predictions.npz" \
  root="$root" split=test "method_name='$name + refine $mode'" physics.enabled=false out_dir="$out"
