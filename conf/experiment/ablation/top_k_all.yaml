# @package _global_
# Ablation (stage 1): no top-k mining in the grasp-success BCE: top_k = every decoded point
# (a plain mean BCE) instead of the hardest quarter (paper: 512 of 2048; stage1_cpu: 256 of 1024).
#   scenegrasp train shapegrasp experiment=stage1_cpu experiment/ablation=top_k_all
loss:
  top_k: ${model.model_config.n_points}
