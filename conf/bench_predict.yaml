# scenegrasp bench predict: end-to-end frames per second of the predictor (image in, every
# object's shape and grasps out) per scene-network preset, image size, backend and object
# count K, with the per-stage breakdown and the FLOP bound. See
# scenegrasp/tasks/bench_predict.py (random weights unless checkpoints are given: the
# cost does not depend on them; exactly K objects are planted in the heatmap).
#
#   scenegrasp bench predict --json predict.json
#   scenegrasp bench predict presets=[fast] backends=[onnxruntime] sizes=[[480,640]] ks=[1,10,20]
#
# Needs the onnx extra for backend onnxruntime (pip install -e ".[onnx]").
defaults:
  - paths: default
  - hydra: default
  - _self_

task_name: bench_predict

presets: [fast, paper]             # scene-network presets (conf/scene_net)
sizes: [[480, 640], [240, 320]]    # [height, width]; 240 is padded to 256 for the network
backends: [torch, onnxruntime, openvino]   # also torch_compile (compiles each size first: minutes)
precisions: [fp32, int8]           # of the onnxruntime / openvino scene network (torch: fp32)
ks: [1, 10]                        # objects per frame (planted)
repeats: 10                        # medians over this many predict() calls
warmup: 2
threads: null                      # torch and onnxruntime intra-op threads; null: all cores
stream: true                       # also the streaming loop (onnxruntime / openvino, 1 + 1 threads)
channels_last: true                # torch network in channels-last memory format
n_points: 1024                     # N of the random stage-1 decoder (experiment=stage1_cpu's)
shape_checkpoint: null             # a trained stage-1 model instead (its N)
scene_checkpoint: null             # a trained stage-2 model instead (give its one preset)
export_dir: null                   # a `scenegrasp export` folder: its graphs, source checkpoints and Table I
seed: 0
