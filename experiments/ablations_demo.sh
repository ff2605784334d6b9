#!/usr/bin/env bash
# The two stage-1 design choices the paper argues for, on the pipeline's small setting
# (experiment=pipeline_stage1 on objects=demo, 5 min each on 2 cores): the baseline, no scale
# input to the decoder (no_scale_input) and no Chamfer gate (no_gate), one Hydra sweep, then
# one table from the runs' metrics.json (experiments/results/ablations_demo/). Needs
# data/generated/objects/demo (`scenegrasp pipeline` or `scenegrasp generate objects objects=demo`).
# The CPU-sized sweep of every ablation is `python experiments/ablations.py` (~4.7 h).
set -euo pipefail
runs=outputs/ablations/demo_stage1
scenegrasp train shapegrasp -m experiment=pipeline_stage1 \
  experiment/ablation=baseline,no_scale_input,no_gate \
  data.root=data/generated/objects/demo scale_figure.enabled=false \
  hydra.sweep.dir=$runs/stage1 'hydra.sweep.subdir=${hydra.runtime.choices.experiment/ablation}'
python experiments/ablations.py --stage 1 --only baseline,no_scale_input,no_gate \
  --runs-dir $runs --out experiments/results/ablations_demo --table-only
