#!/usr/bin/env bash
# Stage 1 judged in the scene (issue 14, item 4): each test object of a scene set at its true
# pose, scale and class with stage 1's shape and grasps decoded from its own embedding, scored by
# scenegrasp eval (the analytic grasp check, and the pybullet check on the top grasps of 20
# frames), with the grasp filter against the observed depth (the default) and without it; then
# which part of the decoded grasps fails (experiments/stage1_grasp_factors.py).
#   bash experiments/stage1_in_scene.sh <stage-1 ckpt> [scene root]
# Results in experiments/results/stage1_in_scene/ (no_filter/: grasp_filter.mode=none).
set -euo pipefail
ckpt=${1:?usage: stage1_in_scene.sh <stage-1 checkpoint> [scene root]}
root=${2:-data/generated/scenes/default}
out=experiments/results/stage1_in_scene
scenegrasp embed objects checkpoint="$ckpt" root="$root"
scenegrasp eval predictions=stage1 stage1.checkpoint="$ckpt" root="$root" out_dir="$out" \
    physics.enabled=true
scenegrasp eval predictions=stage1 stage1.checkpoint="$ckpt" root="$root" \
    out_dir="$out/no_filter" physics.enabled=true grasp_filter.mode=none
python experiments/stage1_grasp_factors.py "$root" "$ckpt" 30 > "$out/grasp_factors.md"
