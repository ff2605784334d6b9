# scenegrasp export: the trained predictor (stage-2 network + stage-1 decoder) as two ONNX
# graphs with dynamic image size and object count, checked against torch on onnxruntime.
#
#   scenegrasp export scene_checkpoint=outputs/train_scenegrasp/.../checkpoints/<best>.ckpt out_dir=export
#   then Predictor.from_onnx("export") or scenegrasp predict onnx_dir=export ...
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
