#!/usr/bin/env bash
# The README's physics table: generate the demo object set (resumes if it exists), then run the
# pybullet check on 50 labelled positives and 50 negatives per category.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
out=experiments/results/physics_check_labels
scenegrasp generate objects objects=demo
scenegrasp check labels root=data/generated/objects/demo \
  positives_per_category=50 negatives_per_category=50 workers=2 "out_dir=$out" "$@"
echo "table: $out/physics_check.md"
