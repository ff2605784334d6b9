#!/usr/bin/env bash
# The whole stage2_cpu budget on the 500-training-scene set (scenes=large): 4,500 steps, the
# recipe's step count (36 epochs of 125 steps on the default set; here 14.4 epochs of 312),
# its warm-up (125 steps) and its decay over all of them, validated every 450 steps, two
# variants side by side on one thread each (max_time caps each at 1 h 40 min):
#   defaults:  today's defaults;
#   class_mean: + scene_net.config.embedding_start=class_mean (better shapes in
#              experiments/stage2_class_head_study.sh).
# Each is scored by `scenegrasp eval` on the 200 test frames (experiments/stage2_variant.sh,
# predicted with predict's defaults: depth refinement and grasp filter), then again predicted
# with `refine.mode=none` (experiments/stage2_refine.sh, results in <name>_refine_none).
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
$variant class_mean "$stage1" "${steps[@]}" scene_net.config.embedding_start=class_mean & b=$!
wait $a || failed=1
wait $b || failed=1
[ $failed = 0 ] || { echo "a variant failed (its log is above)" >&2; exit 1; }
python experiments/stage2_diagnostics.py outputs/stage2_large_recipe/* |
  tee experiments/results/stage2_large_recipe/diagnostics.md
# both again without the depth refinement (experiments/stage2_refine.sh)
failed=0
bash experiments/stage2_refine.sh stage2_large_recipe defaults "$stage1" none & a=$!
bash experiments/stage2_refine.sh stage2_large_recipe class_mean "$stage1" none & b=$!
wait $a || failed=1
wait $b || failed=1
[ $failed = 0 ] || { echo "a refinement run failed (its log is above)" >&2; exit 1; }
