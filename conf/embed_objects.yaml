# scenegrasp embed objects: the stage-1 encoder's embedding of every model of a NOCS-layout
# root's obj_models, the embedding targets of stage 2 (written to <root>/embeddings.npz).
#
#   scenegrasp embed objects checkpoint=outputs/train_shapegrasp/runs/<run>/checkpoints/last.ckpt \
#       root=data/generated/scenes/default
defaults:
  - paths: default
  - hydra: default
  - _self_

task_name: embed_objects

checkpoint: null          # stage-1 checkpoint (required)
root: ${paths.data_dir}/generated/scenes/default
obj_models: null          # null: <root>/obj_models
splits: null              # null: every obj_models split (e.g. [train, val] or [real_train])
n_points: null            # null: the checkpoint's N
batch_size: 32
seed: 0
out: null                 # null: <root>/embeddings.npz
