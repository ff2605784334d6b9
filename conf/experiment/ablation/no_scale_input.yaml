# @package _global_
# Ablation (stage 1): no scale conditioning. The decoder sees the embedding alone (its first
# layer takes E inputs instead of E + 1) and every scale of an object decodes to the same shape
# and grasps; the paper's point is that the scale input lets one embedding serve all sizes.
#   scenegrasp train shapegrasp experiment=stage1_cpu experiment/ablation=no_scale_input
model:
  model_config:
    use_scale: false
