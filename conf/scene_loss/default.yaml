# The stage-2 loss: scenegrasp.losses.scene.SceneLossConfig (REFERENCE section 5).
#   L = 100 MSE(heatmap) + 1 L1(embedding | embedding_mask) + 10 L1(pose | field_mask)
#     + 1 class-balanced CE(segmentation) + 1 smooth-L1(depth | depth_target > depth_min)
# Targets are NOT multiplied by 100 as in the public code (metres, unit rotations, raw
# embeddings): x100 the embedding / pose weights for the public gradient scale. The paper's
# loss: embedding_weight=0.1 pose_weight=0.1 segmentation_balance=pixel (docs/stage2.md).
heatmap_weight: 100.0        # of the heatmap term: 100 for mse, about 1 for focal
heatmap_loss: mse            # mse (paper: on the sigmoid) | focal (CenterNet, on the logits)
embedding_weight: 1.0        # paper 0.1; the code starts at the mean training code (docs/stage2.md)
pose_weight: 10.0            # paper 0.1; x100: the pose term must reach the shared trunk (docs/stage2.md)
segmentation_weight: 1.0
segmentation_balance: class  # class (mean over the classes present) | pixel (paper: mean over pixels)
depth_weight: 1.0
depth_beta: 1.0              # smooth-L1 transition (m)
depth_min: 0.0               # depth pixels with target > this count
ignore_index: -100           # segmentation label left out of the CE
nocs_weight: 3.0             # L1 of the NOCS map on the instances' pixels (scene_net nocs_head only)
cell_class_weight: 1.0       # CE of the cell class logits (scene_net class_head=cell only)
yaw_weight: 1.0              # CE + residual L1 of the yaw bins (scene_net yaw_bins > 0 only)
