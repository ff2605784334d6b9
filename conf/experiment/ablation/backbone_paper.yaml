# @package _global_
# Ablation (stage 2): the published network (scene_net=paper: CenterSnap's ResNet-50-style
# bottleneck trunk, separate heads, ~15.5 GFLOP at 640x480) instead of our CPU preset
# (scene_net=fast, ~2.2 GFLOP). On top of stage2_tiny the widths stay tiny (the experiment sets
# them) but the layout (bottleneck blocks 3-4-6-3, depth refinement, unshared heads) is the paper's.
#   scenegrasp train scenegrasp experiment=stage2_cpu experiment/ablation=backbone_paper
defaults:
  - override /scene_net: paper
