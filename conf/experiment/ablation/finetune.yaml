# @package _global_
# Ablation (stage 2): with the REAL fine-tune. A new run whose network starts from init_from (the
# best checkpoint of the run without fine-tuning: weights only, no optimiser state or step
# count), at the fine-tune learning rate (6e-4 / 6) without warm-up, as experiment=finetune_real
# does; the data is whatever the base experiment and the command line say: a NOCS root's
# Real/train (data.root=<NOCS> data.train_split=Real/train data.val_split=Real/test
# data.flavour=real data.target.unposed=ignore), or for the CPU stand-in the same synthetic root.
# experiments/ablations.py runs both and re-tests both checkpoints on the same test split.
#   scenegrasp train scenegrasp experiment=stage2_cpu experiment/ablation=finetune init_from=<best ckpt>
init_from: ???

model:
  optimizer:
    lr: 1.0e-4
  scheduler:
    warmup_epochs: 0.0
