# @package _global_
# Ablation (stage 1): ten times the grasp weight, lambda_grasp 0.02 instead of the public 0.002
# (lambda_shape stays 0.8): how much the grasp heads pull against the shape once gated in.
#   scenegrasp train shapegrasp experiment=stage1_cpu experiment/ablation=loss_grasp_x10
loss:
  lambda_grasp: 0.02
