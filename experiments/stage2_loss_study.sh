#!/usr/bin/env bash
# Why Table I's recall is low, and two fixes, one at a time: stage2_cpu (the `fast` network on
# scenes=default at 320x256) for 7 epochs (874 steps, the same seed and data) with the paper's
# segmentation and embedding terms, then the class-balanced segmentation loss, then the
# embedding that starts at the mean training code with embedding weight 1 (today's defaults).
# Each run is scored by `scenegrasp eval` on the 200 test frames (experiments/stage2_variant.sh).
#   bash experiments/stage2_loss_study.sh <stage-1 checkpoint>
# About 25 min per run on 2 CPU cores (one thread each, two at a time), 3 min per evaluation.
set -euo pipefail
stage1=$(realpath "${1:?usage: bash experiments/stage2_loss_study.sh <stage-1 checkpoint>}")
root=data/generated/scenes/default
[ -f $root/embeddings.npz ] || scenegrasp embed objects checkpoint="$stage1" root=$root
variant="bash experiments/stage2_variant.sh stage2_loss_study"
$variant a_paper "$stage1" loss.segmentation_balance=pixel loss.embedding_weight=0.1 \
  scene_net.config.embedding_start=random &
$variant b_class_balanced "$stage1" loss.segmentation_balance=class loss.embedding_weight=0.1 \
  scene_net.config.embedding_start=random &
wait
$variant c_mean_start_w1 "$stage1" loss.segmentation_balance=class loss.embedding_weight=1.0 \
  scene_net.config.embedding_start=mean
python experiments/stage2_diagnostics.py outputs/stage2_loss_study/* |
  tee experiments/results/stage2_loss_study/diagnostics.md
