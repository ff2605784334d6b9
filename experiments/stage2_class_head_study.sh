#!/usr/bin/env bash
# Where the class comes from, the limit of Table I's recall: the paper's dense segmentation
# read around the peak, against a cell class head (scene_net.config.class_head=cell: stride-8
# logits from the coarser pyramid levels, read at the peak's cell). stage2_cpu with today's
# defaults otherwise, 7 epochs each, the two side by side on 2 cores, each scored by
# `scenegrasp eval` on the 200 test frames (experiments/stage2_variant.sh).
#   bash experiments/stage2_class_head_study.sh <stage-1 checkpoint>
# About 30 min on 2 CPU cores.
set -euo pipefail
stage1=$(realpath "${1:?usage: bash experiments/stage2_class_head_study.sh <stage-1 checkpoint>}")
root=data/generated/scenes/default
[ -f $root/embeddings.npz ] || scenegrasp embed objects checkpoint="$stage1" root=$root
variant="bash experiments/stage2_variant.sh stage2_class_head_study"
$variant segmentation "$stage1" scene_net.config.class_head=segmentation &
$variant cell "$stage1" scene_net.config.class_head=cell &
wait
python experiments/stage2_diagnostics.py outputs/stage2_class_head_study/* |
  tee experiments/results/stage2_class_head_study/diagnostics.md
