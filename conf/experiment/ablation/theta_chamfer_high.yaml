# @package _global_
# Ablation (stage 1): a looser Chamfer gate, theta_chamfer 0.0056 (twice the paper's 0.0028):
# grasp terms start earlier, on rougher shapes.
#   scenegrasp train shapegrasp experiment=stage1_cpu experiment/ablation=theta_chamfer_high
loss:
  theta_chamfer: 0.0056
