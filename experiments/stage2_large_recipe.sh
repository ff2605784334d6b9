#!/usr/bin/env bash
# The whole stage2_cpu budget on the 500-training-scene set (scenes=large): 4,500 steps, the
# recipe's step count (36 epochs of 125 steps on the default set; here 14.4 epochs of 312),
# its warm-up (125 steps) and its decay over all of them, validated every 450 steps, two
# variants side by side on one thread each (max_time caps each at 1 h 40 min):
#   defaults:  today's defaults;
#   yaw_bins:  + scene_net.config.yaw_bins=12 (its bins had barely started learning after the
#              1,500 steps of experiments/stage2_large_study.sh).
# Each is scored by `scenegrasp eval` on the 200 test frames (experiments/stage2_variant.sh,
# predicted without the depth refinement), then again predicted with `refine.mode=translation`
# (experiments/stage2_refine.sh, results in <name>_refine_translation).
# Needs the scene set and its embeddings from experiments/stage2_large_study.sh's first lines.
#   bash experiments/stage2_large_recipe.sh <stage-1 checkpoint>
set -euo pipefail
stage1=$(realpath "${1:?usage: bash experiments/stage2_large_recipe.sh <stage-1 checkpoint>}")
export ROOT=data/generated/scenes/large
[ -f $ROOT/embeddings.npz ] || { echo "no $ROOT/embeddings.npz: run the first lines of experiments/stage2_large_study.sh" >&2; exit 1; }
steps=(trainer.max_epochs=15 trainer.max_steps=4500 trainer.val_check_interval=450 trainer.check_val_every_n_epoch=null
       model.scheduler.warmup_epochs=0.4 "trainer.max_time=${MAX_TIME:-00:01:40:00}")
variant="bash experiments/stage2_variant.sh stage2_large_recipe"
failed=0
$variant defaults "$stage1" "${steps[@]}" & a=$!
$variant yaw_bins "$stage1" "${steps[@]}" scene_net.config.yaw_bins=12 & b=$!
wait $a || failed=1
wait $b || failed=1
[ $failed = 0 ] || { echo "a variant failed (its log is above)" >&2; exit 1; }
python experiments/stage2_diagnostics.py outputs/stage2_large_recipe/* |
  tee experiments/results/stage2_large_recipe/diagnostics.md
# the depth refinement on both (experiments/stage2_refine.sh)
failed=0
bash experiments/stage2_refine.sh stage2_large_recipe defaults "$stage1" translation & a=$!
bash experiments/stage2_refine.sh stage2_large_recipe yaw_bins "$stage1" translation & b=$!
wait $a || failed=1
wait $b || failed=1
[ $failed = 0 ] || { echo "a refinement run failed (its log is above)" >&2; exit 1; }
