# @package _global_
# Ablation (stage 1): harder top-k mining in the grasp-success BCE, the 64 largest terms per
# object (1/16 of stage1_cpu's 1024 points, a quarter of stage1_tiny's 256).
#   scenegrasp train shapegrasp experiment=stage1_cpu experiment/ablation=top_k_small
loss:
  top_k: 64
