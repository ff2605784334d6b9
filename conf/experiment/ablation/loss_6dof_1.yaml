# @package _global_
# Ablation (stage 1): the 6-DoF keypoint term weighted 1 instead of the public 10, inside the
# grasp loss (lambda_gs 1 and lambda_width 1 unchanged): approach/baseline accuracy against
# grasp-success and width accuracy.
#   scenegrasp train shapegrasp experiment=stage1_cpu experiment/ablation=loss_6dof_1
loss:
  lambda_6dof: 1.0
