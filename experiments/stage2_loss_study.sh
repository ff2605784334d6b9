#!/usr/bin/env bash
# Why Table I's recall is low, and two fixes, one at a time: stage2_cpu (the `fast` network on
# scenes=default at 320x256) for 7 epochs (874 steps, the same seed and data) with the paper's
# segmentation and embedding terms, then the class-balanced segmentation loss, then the
# embedding that starts at the mean training code with embedding weight 1 (today's defaults).
# Each run is predicted on the 200 test frames and scored by `scenegrasp eval`; the IoU factors
# (experiments/iou_factors.py) show how many GT objects get a same-class prediction.
#   bash experiments/stage2_loss_study.sh <stage-1 checkpoint>
# About 25 min per run on 2 CPU cores (two at a time: 1 thread each), 3 min per evaluation.
set -euo pipefail
stage1=$(realpath "${1:?usage: bash experiments/stage2_loss_study.sh <stage-1 checkpoint>}")
root=data/generated/scenes/default
out=experiments/results/stage2_loss_study
mkdir -p "$out"
[ -f $root/embeddings.npz ] || scenegrasp embed objects checkpoint="$stage1" root=$root
declare -A variants=(
  [a_paper]="loss.segmentation_balance=pixel loss.embedding_weight=0.1 scene_net.config.embedding_start=random"
  [b_class_balanced]="loss.segmentation_balance=class loss.embedding_weight=0.1 scene_net.config.embedding_start=random"
  [c_mean_start_w1]="loss.segmentation_balance=class loss.embedding_weight=1.0 scene_net.config.embedding_start=mean"
)
for name in $(printf '%s\n' "${!variants[@]}" | sort); do
  run=outputs/stage2_loss_study/$name
  # shellcheck disable=SC2086
  [ -f $run/metrics.json ] || OMP_NUM_THREADS=1 scenegrasp train scenegrasp experiment=stage2_cpu \
    model.shape_checkpoint="$stage1" trainer.max_epochs=7 trainer.max_time=null test=false \
    ${variants[$name]} hydra.run.dir=$run
  scenegrasp predict scene_checkpoint=$run/checkpoints/last.ckpt shape_checkpoint="$stage1" \
    root=$root split=test gs_threshold=0.0 out_dir=$run/predict_test
  scenegrasp eval predictions=$run/predict_test/predictions.npz root=$root split=test \
    "method_name='$name'" physics.enabled=false out_dir=$out/$name
  python experiments/iou_factors.py $run/predict_test/predictions.npz $root test > $out/$name/iou_factors.md
done
python experiments/stage2_diagnostics.py outputs/stage2_loss_study/* | tee $out/diagnostics.md
