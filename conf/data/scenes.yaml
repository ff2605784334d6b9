# Stage-2 data: RGB-D frames of a NOCS-layout root (ours, NOCS CAMERA or REAL) with the
# stage-2 targets (scenegrasp.data.scene_data.SceneDataModule, scene_targets.SceneTargetConfig).
# Ours: `scenegrasp generate scenes`, then `scenegrasp embed objects checkpoint=<stage-1 ckpt>`.
# NOCS: root=<NOCS root> train_split=CAMERA/train val_split=CAMERA/val flavour=camera
#       target.unposed=ignore (CAMERA ships no poses: they are recovered, and may fail).
_target_: scenegrasp.data.scene_data.SceneDataModule
root: ${paths.data_dir}/generated/scenes/default
train_split: train
val_split: val
test_split: test
flavour: auto                # auto | ours | camera | real
obj_models: null             # null: <root>/obj_models
embeddings_path: null        # <root>/embeddings.npz from `scenegrasp embed objects`; null: none
batch_size: 8
num_workers: 2
max_frames: null
# a virtual camera {fx, fy, cx, cy, width, height} the frames are resampled into (same optical
# centre; e.g. half the rendered size on a CPU); null: as stored
camera: null
seed: ${seed}
target:                      # SceneTargetConfig (REFERENCE section 5)
  stride: 8
  heatmap_cov_factor: 0.8
  min_pixels: 20
  embedding_dim: 128
augment:                     # AugmentConfig: only on the training split, inputs only
  enabled: true
depth_noise:                 # DepthNoiseConfig of the on-the-fly sensor noise; null: none
  enabled: true
