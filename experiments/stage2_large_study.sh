#!/usr/bin/env bash
# More scenes and yaw bins, the two levers the stage2_cpu curves point at (experiments/README.md, stage 2):
# a scene set with 500 training scenes (scenes=large, 2,500 frames) instead of 200, the same
# val and test splits (scenes are seeded per split and index, so they are the default set's
# frames), and stage2_cpu runs on it two at a time, one thread each, the same 1,500 steps (4.8
# epochs of 312 steps; the learning rate decays over them), validated every 150 steps:
#   defaults:  today's defaults;
#   yaw_bins:  + scene_net.config.yaw_bins=12 (yaw of cameras, laptops and mugs from 12 bins
#              of 30 deg plus a residual), loss.yaw_weight 1;
#   then yaw_bins_w5 and yaw_bins_w20: the same with loss.yaw_weight 5 and 20;
#   then defaults_seed1 and yaw_bins_seed1: the first pair again with seed 1.
# Each is scored by `scenegrasp eval` on the 200 test frames (experiments/stage2_variant.sh).
# The scene generation is not counted in a recipe's budget.
#   bash experiments/stage2_large_study.sh <stage-1 checkpoint>
# The runs of experiments/README.md took theirs from stage1_cpu capped at 25 min (4 epochs):
#   scenegrasp train shapegrasp experiment=stage1_cpu trainer.max_time=00:00:25:00
# About 35 min a pair of runs on 2 CPU cores, after the scenes (12.5 min on 1 core).
set -euo pipefail
stage1=$(realpath "${1:?usage: bash experiments/stage2_large_study.sh <stage-1 checkpoint>}")
export ROOT=data/generated/scenes/large
scenegrasp generate scenes scenes=large out_dir=$ROOT
[ -f $ROOT/embeddings.npz ] || scenegrasp embed objects checkpoint="$stage1" root=$ROOT
steps=(trainer.max_epochs=10 trainer.max_steps=1500 trainer.val_check_interval=150
       model.scheduler.warmup_epochs=0.2 "trainer.max_time=${MAX_TIME:-null}")
pair() {  # <name> <overrides> <name> <overrides>: two variants side by side
  local variant="bash experiments/stage2_variant.sh stage2_large_study" failed=0 a b
  # shellcheck disable=SC2086  # the overrides are word lists
  $variant "$1" "$stage1" "${steps[@]}" $2 & a=$!
  # shellcheck disable=SC2086
  $variant "$3" "$stage1" "${steps[@]}" $4 & b=$!
  wait $a || failed=1
  wait $b || failed=1
  [ $failed = 0 ] || { echo "a variant failed (its log is above)" >&2; exit 1; }
}
pair defaults "" yaw_bins "scene_net.config.yaw_bins=12"
pair yaw_bins_w5 "scene_net.config.yaw_bins=12 loss.yaw_weight=5" \
     yaw_bins_w20 "scene_net.config.yaw_bins=12 loss.yaw_weight=20"
pair defaults_seed1 "seed=1" yaw_bins_seed1 "scene_net.config.yaw_bins=12 seed=1"
python experiments/stage2_diagnostics.py outputs/stage2_large_study/* |
  tee experiments/results/stage2_large_study/diagnostics.md
