# Stage-1 data: the (instance, scale) grasp-label files of an object set
# (scenegrasp.data.shape_grasp.ShapeGraspDataModule). Make the set with
# `scenegrasp generate objects` (objects=default writes data/generated/objects/default).
_target_: scenegrasp.data.shape_grasp.ShapeGraspDataModule
root: ${paths.data_dir}/generated/objects/default
batch_size: 128           # REFERENCE 4 (public code)
num_workers: 2
n_points: 2048            # encoder input points per item (<= the labeller's n_points)
categories: null          # null: every category of the set; or e.g. [mug, bowl]
train_split: train
val_split: val
test_split: test
seed: ${seed}
augment: false
pin_memory: false
drop_last: false
