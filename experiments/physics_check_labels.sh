#!/usr/bin/env bash
# The physics table of experiments/README.md: generate the physics_check object set (12 instances per category,
# 4 scales each; resumes if it exists), then run the pybullet check on 50 labelled positives and
# 50 negatives per category, drawn uniformly from all its labelled points.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
out=experiments/results/physics_check_labels
scenegrasp generate objects objects=physics_check
scenegrasp check labels root=data/generated/objects/physics_check \
  positives_per_category=50 negatives_per_category=50 workers=2 "out_dir=$out" "$@"
echo "table: $out/physics_check.md"
