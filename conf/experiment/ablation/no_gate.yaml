# @package _global_
# Ablation (stage 1): no Chamfer gate. The grasp terms count for every sample from the first
# step, also while the decoded shape is still far from the object (the paper gates them until
# the sample's Chamfer distance is below theta_chamfer, so that grasp labels are transferred
# onto a shape that resembles the object).
#   scenegrasp train shapegrasp experiment=stage1_cpu experiment/ablation=no_gate
loss:
  gate: false
