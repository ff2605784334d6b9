#!/usr/bin/env bash
# The ablation table of experiments/README.md, `--size small` of experiments/ablations.py.
# Stage 1 on the default object set with the pipeline's network (N = 512, 675 steps a run,
# ~7 min each on 2 cores): the baseline, the two design choices the paper argues for (no scale
# input, no Chamfer gate) over three seeds, the two gate thresholds over two, the other ablations
# over one. Stage 2 on the pipeline's demo scenes (6 epochs, ~3 min a run) with the fine-tune.
# About 2.5 h on 2 cores; rerunning it resumes every unfinished run and returns at once for
# finished ones.
# Needs data/generated/objects/default (`scenegrasp generate objects`) and the pipeline's demo
# scenes with their embeddings (`scenegrasp pipeline`: data/generated/scenes/demo,
# outputs/pipeline/embeddings.npz).
set -euo pipefail
runs=${RUNS:-outputs/ablations/small}
out=experiments/results/ablations_small
need() {  # a file the sweep needs, and the command that makes it
  [[ -e "$1" ]] || { echo "ablations_small.sh: missing $1; make it with: $2" >&2; exit 2; }
}
need data/generated/objects/default/manifest.json "scenegrasp generate objects"
need data/generated/scenes/demo/manifest.json "scenegrasp pipeline"
need outputs/pipeline/embeddings.npz "scenegrasp pipeline"
embeddings=$(realpath outputs/pipeline/embeddings.npz)
common=(--size small --runs-dir "$runs" --out "$out" --no-finetune)
python experiments/ablations.py "${common[@]}" --stage 1 --seeds 0,1,2 \
  --only baseline,no_scale_input,no_gate || true
python experiments/ablations.py --size small --runs-dir "$runs" --out "$out" --stage 2 \
  --set2 "data.embeddings_path=$embeddings" || true
python experiments/ablations.py "${common[@]}" --stage 1 --seeds 0 \
  --only theta_chamfer_low,theta_chamfer_high,loss_grasp_x10,loss_6dof_1,top_k_all,top_k_small || true
# the Chamfer gate's two thresholds over a second seed (seed 0 ran just above)
python experiments/ablations.py "${common[@]}" --stage 1 --seeds 1 \
  --only theta_chamfer_low,theta_chamfer_high || true
python experiments/ablations.py --size small --runs-dir "$runs" --out "$out" --table-only
