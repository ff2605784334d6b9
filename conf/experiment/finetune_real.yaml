# @package _global_
# Fine-tune on NOCS REAL-train from a CAMERA-trained (or our synthetic-trained) stage-2
# checkpoint (REFERENCE 5): its network weights only (no optimiser state or step count), a
# lower LR, the same network config as the checkpoint (a different one is refused, naming the
# fields and tensors).
#   scenegrasp train scenegrasp experiment=finetune_real init_from=<CAMERA ckpt> \
#       data.root=<NOCS root> data.embeddings_path=<embeddings of the REAL models>
init_from: ???

data:
  root: ${paths.data_dir}/nocs
  train_split: Real/train
  val_split: Real/test
  test_split: null
  flavour: real
  target:
    unposed: ignore          # NOCS lists objects whose pose recovery fails

model:
  optimizer:
    lr: 1.0e-4               # 6e-4 / 6: fine-tuning
  scheduler:
    warmup_epochs: 0.0
  val_pose_map: true

trainer:
  max_epochs: 20
