#!/usr/bin/env bash
# Does the stage-2 pose head learn with a stronger pose / embedding loss? The pipeline's stage 2
# (experiment=pipeline_stage2 on scenes=demo, same seed and data) with the paper's weights
# (0.1, 0.1: our targets are metres and raw embeddings, the public code's are x100), and with
# both weights x100 (10, 10) and the pose weight alone x100. Needs `scenegrasp pipeline` first
# (its scenes, embeddings and stage-1 checkpoint). Writes experiments/results/stage2_loss_weights.md.
set -euo pipefail
pipe=outputs/pipeline
stage1=$(python -c "import json; print(json.load(open('$pipe/pipeline.json'))['shape_checkpoint'])")
common=(experiment=pipeline_stage2 data.root=data/generated/scenes/demo
        data.embeddings_path=$pipe/embeddings.npz model.shape_checkpoint=$stage1 test=false)
for variant in "0.1 0.1" "10 0.1" "10 10"; do
  set -- $variant
  run=outputs/stage2_loss_weights/pose$1_emb$2
  [ -f $run/metrics.json ] || scenegrasp train scenegrasp "${common[@]}" loss.pose_weight=$1 \
    loss.embedding_weight=$2 hydra.run.dir=$run
done
python - <<'PY'
import csv, pathlib
rows = ["| pose weight | embedding weight | epoch | val/loss_heatmap | val/pose_rotation | val/pose_translation (m) | val/pose_scale (m) | val/iou25 | val/10deg10cm |",
        "|---|---|---|---|---|---|---|---|---|"]
for run in sorted(pathlib.Path("outputs/stage2_loss_weights").iterdir()):
    pose, emb = run.name.replace("pose", "").split("_emb")
    vals = [r for r in csv.DictReader(open(run / "csv" / "metrics.csv")) if r.get("val/loss")]
    for r in (vals[len(vals) // 2 - 1], vals[-1]):
        cells = [f"{float(r[k]):.4g}" for k in ("val/loss_heatmap", "val/pose_rotation",
                 "val/pose_translation", "val/pose_scale", "val/iou25", "val/10deg10cm")]
        rows.append(f"| {pose} | {emb} | {r['epoch']} | " + " | ".join(cells) + " |")
out = pathlib.Path("experiments/results/stage2_loss_weights.md")
out.write_text("\n".join(rows) + "\n")
print(out.read_text())
PY
