#!/usr/bin/env bash
# Paper Tables I-III on the held-out synthetic test split with the CPU-sized stage 2
# (experiment=stage2_cpu, the fast preset): scenes, stage-1 embeddings, training, prediction of
# the whole test split (every grasp kept with its score: gs_threshold=0, so the success-coverage
# sweep sees all scores), evaluation (analytic and pybullet grasp checks). Every step resumes or
# is skipped when its output is there, so a killed run continues with the same command.
#   bash experiments/stage2_cpu.sh <stage-1 checkpoint>     # e.g. the best of stage1_cpu.sh
# Results (tables as Markdown and CSV beside the paper's, the mAP and success-coverage plots,
# metrics.json, wall clock) into experiments/results/stage2_cpu/.
set -euo pipefail
stage1=$(realpath "${1:?usage: bash experiments/stage2_cpu.sh <stage-1 checkpoint>}")
out=experiments/results/stage2_cpu
root=data/generated/scenes/default
run=${RUN_DIR:-outputs/train_scenegrasp/stage2_cpu}
mkdir -p "$out"
start=$(date +%s)
scenegrasp generate scenes out_dir=$root                        # resumes; skips finished scenes
[ -f $root/embeddings.npz ] || scenegrasp embed objects checkpoint="$stage1" root=$root
scenegrasp train scenegrasp experiment=stage2_cpu model.shape_checkpoint="$stage1" \
  hydra.run.dir="$run"                                           # resumes from last.ckpt
echo "training wall clock (this invocation): $(( $(date +%s) - start )) s" | tee "$out/wall_clock.txt"
best=$(python -c "import json; print(json.load(open('$run/metrics.json'))['best_checkpoint'])")
scenegrasp predict scene_checkpoint="$run/$best" root=$root split=test gs_threshold=0.0 out_dir="$run/predict_test"
scenegrasp eval predictions="$run/predict_test/predictions.npz" root=$root split=test \
  "method_name='ours (stage2_cpu)'" physics.enabled=true out_dir="$out/eval"
scenegrasp export scene_checkpoint="$run/$best" out_dir="$run/onnx"   # checked against torch
cp "$run/metrics.json" "$run/config.yaml" "$run/csv/metrics.csv" "$run/onnx/export.json" "$out/"
echo "total wall clock (this invocation): $(( $(date +%s) - start )) s" | tee -a "$out/wall_clock.txt"
