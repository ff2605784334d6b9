# The stage-2 scene network (scenegrasp.models.scene_net.network.SceneGraspNet), the published
# layout: CenterSnap's public simnet code at its defaults (num_filters_scale=4, BatchNorm), as
# SceneGrasp uses it. About 15.5 GFLOP at 640x480. Same as SceneGraspNetConfig.paper().
_target_: scenegrasp.models.scene_net.network.SceneGraspNet

# scenegrasp.models.scene_net.network.SceneGraspNetConfig (REFERENCE 5)
config:
  rgb_stem_channels: 32             # 7x7/2 conv + BN + ReLU + 3x3/2 max-pool -> stride 4
  depth_stem_channels: 1            # same stem shape on depth ...
  depth_refine_channels: 32         # ... then a pre-activation residual block 1 -> 32 (0: none)
  depth_refine_dilation: 5
  block: bottleneck                 # basic (ResNet-18/34) | bottleneck (ResNet-50)
  blocks_per_stage: [3, 4, 6, 3]    # strides 4, 8, 16, 32
  stage_widths: [64, 128, 256, 512]
  bottleneck_widths: [32, 64, 128, 256]
  stride_in_1x1: true               # stride on the first 1x1 (MSRA), as the public code
  separable: false                  # depthwise-separable 3x3 convs after the stems
  fpn_channels: 64                  # p2-p5
  dense_head_channels: 32           # heatmap / segmentation / depth merges at stride 4, x4 bilinear
  cell_head_channels: 32            # embedding / pose merges of p3-p5 at stride 8
  dense_head_stride: 4              # 4 | 8 (8 also drops p2)
  shared_heads: false               # one merge per output, as published
  num_classes: 7                    # background + 6 NOCS categories
  embedding_dim: 128                # the stage-1 AE's embedding
  rotation: 9d                      # 9d (SVD-orthonormalised) | 6d (Gram-Schmidt)
  pose_encoding: anchored           # anchored (cell offsets, observed depth, ray) | absolute (paper)
  scale_encoding: class_prior       # anchored scale: class_prior (x median training scale) | apparent (x depth)
  nocs_head: false                  # + a dense NOCS-map head; decoding fits poses to it (nocs_fit)
  nocs_pose: rotation               # what that fit gives: rotation | all (rotation, t, scale)
  embedding_start: mean              # mean (residuals from the overall mean code) | class_mean (from its class's mean: the fast preset's) | random (public)
  class_head: segmentation           # segmentation (paper: logits around the peak) | cell (stride-8 logits)
  yaw_bins: 0                        # K > 0: yaw of camera, laptop, mug from K bins + residuals; 0: the rotation channels
  depth_scale: 0.255                # input depth / 0.255 m (the public code feeds mm / 255)
  rgb_mean: [0.485, 0.456, 0.406]   # ImageNet, on RGB in [0, 1]
  rgb_std: [0.229, 0.224, 0.225]
  check_inputs: true                # refuse NaN/inf, RGB outside [0, 1], negative depth
