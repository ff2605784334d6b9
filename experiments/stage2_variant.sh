#!/usr/bin/env bash
# One variant of a stage-2 study: stage2_cpu with the given overrides for 7 epochs (874 steps,
# one thread, so two variants can share 2 cores; later overrides win), predicted on the 200
# test frames of the scene root, scored by `scenegrasp eval`, with the IoU factors
# (experiments/iou_factors.py). Training is skipped when the run has finished, and scoring when
# its results are newer than the checkpoint; a killed run starts again.
#   [ROOT=<scenes root>] bash experiments/stage2_variant.sh <study> <name> <stage-1 checkpoint> [overrides...]
# ROOT defaults to data/generated/scenes/default (its embeddings.npz must be there). Runs into
# outputs/<study>/<name>, results into experiments/results/<study>/<name>.
set -euo pipefail
study=${1:?usage: stage2_variant.sh <study> <name> <stage-1 checkpoint> [overrides...]}
name=${2:?variant name}
stage1=$(realpath "${3:?stage-1 checkpoint}")
shift 3
root=${ROOT:-data/generated/scenes/default}
run=outputs/$study/$name
out=experiments/results/$study/$name
mkdir -p "$out"
[ -f "$run/metrics.json" ] || OMP_NUM_THREADS=1 scenegrasp train scenegrasp experiment=stage2_cpu \
  model.shape_checkpoint="$stage1" trainer.max_epochs=7 trainer.max_time=null test=false \
  data.root="$root" "$@" hydra.run.dir="$run"
cp "$run/csv/metrics.csv" "$out/learning_curves.csv"
# scored already, from this checkpoint: nothing to redo
[ "$out/metrics.json" -nt "$run/checkpoints/last.ckpt" ] && [ -f "$out/iou_factors.md" ] && exit 0
OMP_NUM_THREADS=1 scenegrasp predict scene_checkpoint="$run/checkpoints/last.ckpt" \
  shape_checkpoint="$stage1" root=$root split=test gs_threshold=0.0 out_dir="$run/predict_test"
OMP_NUM_THREADS=1 scenegrasp eval predictions="$run/predict_test/predictions.npz" root=$root \
  split=test "method_name='$name'" physics.enabled=false out_dir="$out"
python experiments/iou_factors.py "$run/predict_test/predictions.npz" $root test > "$out/iou_factors.md"
