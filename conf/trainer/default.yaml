# lightning.pytorch.Trainer (https://lightning.ai/docs/pytorch/stable/common/trainer.html).
# The train task adds the callbacks and loggers of the `callbacks` and `logger` groups.
_target_: lightning.pytorch.Trainer
default_root_dir: ${paths.output_dir}
accelerator: auto            # cpu | gpu | auto (a GPU when there is one)
devices: 1
max_epochs: 200
max_steps: -1                # > 0: stop there (and decay the learning rate over it) first
min_epochs: 1
precision: 32-true           # the Chamfer gate compares 1e-3 squared distances: full precision
gradient_clip_val: null
log_every_n_steps: 10
check_val_every_n_epoch: 1
val_check_interval: null     # an int: validate every that many training batches
num_sanity_val_steps: 2
deterministic: false         # true: deterministic kernels (slower; GPU needs CUBLAS_WORKSPACE_CONFIG)
benchmark: false
enable_progress_bar: true
