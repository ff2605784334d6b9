# @package _global_
# Ablation (stage 1): a stricter Chamfer gate, theta_chamfer 0.0014 (half the paper's 0.0028,
# squared-distance Chamfer in canonical units): grasp terms start later, on better shapes. Other
# values: loss.theta_chamfer=<value> on the command line (or a sweep: -m loss.theta_chamfer=...).
#   scenegrasp train shapegrasp experiment=stage1_cpu experiment/ablation=theta_chamfer_low
loss:
  theta_chamfer: 0.0014
