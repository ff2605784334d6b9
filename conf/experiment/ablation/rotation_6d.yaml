# @package _global_
# Ablation (stage 2): the 6-D rotation representation (two columns, Gram-Schmidt) in the pose
# map instead of the 9-D one projected onto SO(3) by SVD; the pose head has 10 channels, not 13.
#   scenegrasp train scenegrasp experiment=stage2_cpu experiment/ablation=rotation_6d
scene_net:
  config:
    rotation: 6d
