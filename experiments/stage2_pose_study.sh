#!/usr/bin/env bash
# What makes stage 2 learn poses on held-out frames, one factor at a time: the pipeline's stage 2
# (experiment=pipeline_stage2, the `fast` network, 14 epochs on scenes=demo, same seed and data)
# with the paper's absolute pose channels, then the image-anchored ones, the focal heatmap loss
# with pose weight 1, the class-prior scale, pose weight 10 and a NOCS-map head.
# Needs `scenegrasp pipeline` first (its scenes, embeddings and stage-1 checkpoint). Each run
# takes 5-15 min on 2 CPU cores. Prints (and writes) the diagnostics table of the last
# validation epoch: experiments/results/stage2_pose_study.md.
set -euo pipefail
pipe=outputs/pipeline
stage1=$(python -c "import json; print(json.load(open('$pipe/pipeline.json'))['shape_checkpoint'])")
common=(experiment=pipeline_stage2 data.root=data/generated/scenes/demo
        data.embeddings_path=$pipe/embeddings.npz model.shape_checkpoint=$stage1 test=false
        trainer.max_time=null trainer.max_epochs=14 model.decode.centre_nms=0
        data.max_frames=180)   # the first 60 training scenes (the study predates scenes=demo at 150)
# Each variant changes one thing from the one before it (experiments/README.md has the table).
declare -A variants=(
  [a_absolute]="scene_net.config.pose_encoding=absolute loss.pose_weight=0.1 model.decode.threshold=0.5"
  [b_anchored]="scene_net.config.scale_encoding=apparent loss.pose_weight=0.1 model.decode.threshold=0.5"
  [c_focal_pw1]="scene_net.config.scale_encoding=apparent loss.pose_weight=1.0 model.decode.threshold=0.5 loss.heatmap_loss=focal loss.heatmap_weight=1.0"
  [d_class_prior_pw1]="loss.pose_weight=1.0 model.decode.threshold=0.3"
  [e_pw10]="loss.pose_weight=10.0 model.decode.threshold=0.3"
  [f_nocs_head]="loss.pose_weight=10.0 model.decode.threshold=0.3 scene_net.config.nocs_head=true"
)
runs=()
for name in $(printf '%s\n' "${!variants[@]}" | sort); do
  run=outputs/stage2_pose_study/$name
  # shellcheck disable=SC2086
  [ -f $run/metrics.json ] || scenegrasp train scenegrasp "${common[@]}" ${variants[$name]} \
    hydra.run.dir=$run
  runs+=("$run")
done
mkdir -p experiments/results
python experiments/stage2_diagnostics.py "${runs[@]}" | tee experiments/results/stage2_pose_study.md
