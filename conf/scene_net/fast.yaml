# The stage-2 scene network (scenegrasp.models.scene_net.network.SceneGraspNet), our real-time
# CPU layout: about 2.2 GFLOP at 640x480 (paper: 15.5), same outputs and shapes.
# Same as SceneGraspNetConfig.fast().
_target_: scenegrasp.models.scene_net.network.SceneGraspNet

# scenegrasp.models.scene_net.network.SceneGraspNetConfig (REFERENCE 5)
config:
  rgb_stem_channels: 16             # 7x7/2 conv + BN + ReLU + 3x3/2 max-pool -> stride 4
  depth_stem_channels: 8            # same stem shape on depth
  depth_refine_channels: 0          # no residual block after the depth stem
  depth_refine_dilation: 5          # (unused without the block)
  block: basic                      # basic (ResNet-18/34) | bottleneck (ResNet-50)
  blocks_per_stage: [1, 1, 2, 1]    # strides 4, 8, 16, 32
  stage_widths: [16, 32, 64, 128]
  bottleneck_widths: [32, 64, 128, 256]  # (unused by basic blocks)
  stride_in_1x1: true               # (unused by basic blocks)
  separable: false                  # plain 3x3 convs ran faster per FLOP on CPU
  fpn_channels: 32                  # p2-p5
  dense_head_channels: 16           # one shared stride-4 merge: heatmap + segmentation + depth
  cell_head_channels: 32            # one shared stride-8 merge of p3-p5: embedding + pose
  dense_head_stride: 4              # 4 | 8 (8 also drops p2)
  shared_heads: true
  num_classes: 7                    # background + 6 NOCS categories
  embedding_dim: 128                # the stage-1 AE's embedding
  rotation: 9d                      # 9d (SVD-orthonormalised) | 6d (Gram-Schmidt)
  pose_encoding: anchored           # anchored (cell offsets, observed depth, ray) | absolute (paper)
  scale_encoding: class_prior       # anchored scale: class_prior (x median training scale) | apparent (x depth)
  nocs_head: false                  # + a dense NOCS-map head; decoding fits poses to it (nocs_fit)
  nocs_pose: rotation               # what that fit gives: rotation | all (rotation, t, scale)
  embedding_start: class_mean        # class_mean (residuals from its class's mean code) | mean (from the overall mean) | random (public)
  class_head: segmentation           # segmentation (paper: logits around the peak) | cell (stride-8 logits)
  yaw_bins: 0                        # K > 0: yaw of camera, laptop, mug from K bins + residuals; 0: the rotation channels
  depth_scale: 0.255                # input depth / 0.255 m (as the paper preset)
  rgb_mean: [0.485, 0.456, 0.406]   # ImageNet, on RGB in [0, 1]
  rgb_std: [0.229, 0.224, 0.225]
  check_inputs: true                # refuse NaN/inf, RGB outside [0, 1], negative depth
