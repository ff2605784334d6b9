#!/usr/bin/env bash
# The class and the shape code at the peaks, which bound Table I: stage2_cpu with today's
# defaults for 7 epochs (874 steps, as row c of the loss study), against
#   cell:       a cell class head (scene_net.config.class_head=cell: stride-8 class logits from
#               the coarser pyramid levels, read at the peak's cell) instead of the dense
#               segmentation read around the peak;
#   class_mean: embedding channels as residuals from the mean code of the cell's class
#               (scene_net.config.embedding_start=class_mean) instead of the overall mean code.
# Each run is scored by `scenegrasp eval` on the 200 test frames (experiments/stage2_variant.sh);
# the defaults run is the loss study's row c again (same recipe and seed).
#   bash experiments/stage2_class_head_study.sh <stage-1 checkpoint>
# About 30 min per pair of runs on 2 CPU cores.
set -euo pipefail
stage1=$(realpath "${1:?usage: bash experiments/stage2_class_head_study.sh <stage-1 checkpoint>}")
root=data/generated/scenes/default
[ -f $root/embeddings.npz ] || scenegrasp embed objects checkpoint="$stage1" root=$root
variant="bash experiments/stage2_variant.sh stage2_class_head_study"
$variant cell "$stage1" scene_net.config.class_head=cell &
$variant class_mean "$stage1" scene_net.config.embedding_start=class_mean &
wait
$variant defaults "$stage1"
python experiments/stage2_diagnostics.py outputs/stage2_class_head_study/* |
  tee experiments/results/stage2_class_head_study/diagnostics.md
