# scenegrasp export: the trained predictor (stage-2 network + stage-1 decoder) as two ONNX
# graphs with dynamic image size and object count, checked against torch on onnxruntime, and
# optionally an int8 scene network; each runtime x precision is judged by Table I.
#
#   scenegrasp export scene_checkpoint=outputs/train_scenegrasp/.../checkpoints/<best>.ckpt out_dir=export
#   scenegrasp export scene_checkpoint=... out_dir=export precision=int8 calibration.root=data/generated/scenes/default
#   then Predictor.from_onnx("export", runtime="openvino", precision="int8") or
#   scenegrasp predict onnx_dir=export runtime=openvino precision=int8 ...
#
# Needs the onnx extra: pip install -e ".[onnx]". See scenegrasp/inference/onnx_export.py.
defaults:
  - paths: default
  - hydra: default
  - _self_

task_name: export

scene_checkpoint: null     # the stage-2 checkpoint (required)
shape_checkpoint: null     # the stage-1 checkpoint; null: the one the stage-2 run names
out_dir: null              # null: the run folder
height: 480                # traced at this size (H, W dynamic afterwards; multiples of 32)
width: 640
opset: 17
atol: 1e-4                 # max|onnx - torch| <= atol * max(1, max|torch|) for every output
threads: null              # intra-op threads of the runtimes while checking (null: all cores)

# int8: also write scene_net_int8.onnx, statically quantised (QDQ) on training frames
precision: fp32            # fp32 | int8
calibration:
  root: null               # the scene root to calibrate on (required for int8)
  split: train
  frames: 32
  method: minmax           # minmax | percentile
  activations: uint8       # uint8 (asymmetric) | int8 (symmetric)
  keep_heads_fp32: true    # the last convolution of each output head stays fp32

# Table I of every runtime x precision against torch on held-out frames (IoU50, 10deg10cm)
check:
  root: null               # null: calibration.root; both null: no Table-I check
  split: val
  max_frames: 60
  max_drop: 1.0            # points of IoU50 and 10deg10cm a converted model may lose
  runtimes: [onnxruntime, openvino]
