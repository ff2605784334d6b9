# scenegrasp predict: the trained two-stage model on one RGB-D image; writes predictions.json
# (readable), predictions.npz (the evaluation's format, one frame), overlay.png and scene.glb
# into the run folder (or out_dir). See scenegrasp/tasks/predict.py.
#
#   scenegrasp predict scene_checkpoint=<stage-2 ckpt> shape_checkpoint=<stage-1 ckpt> \
#       frame=data/generated/scenes/default/test/00000/0000          # a NOCS-layout prefix
#   scenegrasp predict scene_checkpoint=<ckpt> rgb=img.png depth=depth.png \
#       intrinsics=[591.0125,590.16775,322.525,244.11084]             # fx, fy, cx, cy
#   scenegrasp predict scene_checkpoint=<ckpt> root=data/generated/scenes/default split=test
#       (a whole split -> predictions.npz; then scenegrasp eval predictions=<it> root=... split=test)
defaults:
  - paths: default
  - hydra: default
  - refine: default          # conf/refine/default.yaml: refine.mode=none turns it off
  - grasp_filter: default    # grasps hitting the observed depth dropped (conf/grasp_filter/)
  - _self_

task_name: predict

scene_checkpoint: null     # the stage-2 checkpoint (required)
shape_checkpoint: null     # the stage-1 checkpoint; null: the one the stage-2 run names
onnx_dir: null             # instead of the checkpoints: a `scenegrasp export` folder (onnxruntime)
runtime: onnxruntime       # with onnx_dir: onnxruntime | openvino
precision: fp32            # with onnx_dir: fp32 | int8 (an export made with precision=int8)
# input: a NOCS-layout frame prefix (<prefix>_color.png, _depth.png, K from _label.json or
# intrinsics) ...
frame: null
# ... or an image pair: rgb png, depth png (uint16 mm) / npy (uint16 mm or float m)
rgb: null
depth: null
intrinsics: null           # [fx, fy, cx, cy] or a 3x3 K; needed with rgb/depth
depth_scale: null          # metres per stored depth unit (0.001: mm); null: uint16 mm, float m
frame_id: null             # the id in predictions.npz; null: from the frame path / file name
# ... or a whole split of a NOCS-layout root: one predictions.npz for `scenegrasp eval`
root: null
split: test
flavour: auto
max_frames: null

device: cpu
resample: true             # resample into the training camera when the checkpoint's is known
heatmap_threshold: null    # null: the stage-2 run's decode threshold (default 0.5)
min_distance: null         # null: the stage-2 run's (default 10 px)
centre_nms: null           # null: the stage-2 run's; x the larger scale, same-class 3D centres (0: off)
max_peaks: 50
gs_threshold: 0.5          # grasps kept with success above this
top_grasps: 5              # per object, in overlay.png, scene.glb and predictions.json
glb: true                  # write scene.glb
glb_max_points: 20000      # observed points in scene.glb (subsampled)
out_dir: null              # null: the run folder
