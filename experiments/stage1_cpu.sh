#!/usr/bin/env bash
# Stage 1 on 2 CPU cores in at most one hour (experiment=stage1_cpu); its metrics, config and
# scale figure (the first test object decoded at four scales) into experiments/results/stage1_cpu/.
#   bash experiments/stage1_cpu.sh        # needs data/generated/objects/default (scenegrasp generate objects)
set -euo pipefail
out=experiments/results/stage1_cpu
mkdir -p "$out"
run=outputs/train_shapegrasp/runs/stage1_cpu_$(date +%Y%m%d_%H%M%S)
start=$(date +%s)
scenegrasp train shapegrasp experiment=stage1_cpu hydra.run.dir="$run"
echo "wall clock: $(( $(date +%s) - start )) s"
cp "$run/metrics.json" "$run/config.yaml" "$run/scale_figure.png" "$out/"
