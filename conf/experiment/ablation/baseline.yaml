# @package _global_
# Ablation reference: no change. The row every other ablation of the same base is compared with
# (the paper's choices: scale input, Chamfer gate theta 0.0028, the public loss weights and top-k;
# stage 2: the `fast` network preset with the 9-D rotation, no fine-tune).
#   scenegrasp train shapegrasp experiment=stage1_cpu experiment/ablation=baseline
