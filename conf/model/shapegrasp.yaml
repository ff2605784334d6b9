# The stage-1 LightningModule (scenegrasp.models.shape_grasp_module.ShapeGraspModule): the
# auto-encoder's sizes, its optimiser and LR schedule. The loss comes from the `loss` group.
_target_: scenegrasp.models.shape_grasp_module.ShapeGraspModule

# scenegrasp.models.shape_grasp_ae.ShapeGraspAEConfig; defaults are the paper's (REFERENCE 4)
model_config:
  n_points: 2048                    # N points decoded per object
  embedding_dim: 128
  encoder_point_widths: [64, 128]   # per-point convs 3 -> 64 -> 128, then the global max-pool
  encoder_global_widths: [256, 1024]  # [point 128 | global 128] -> 256 -> 1024 -> max-pool
  decoder: mlp                      # mlp (the paper's) | pointwise (shared per-point MLP, any N)
  decoder_widths: [512, 1024]       # mlp: FC 129 -> 512 -> 1024 -> N * 20
  pointwise_width: 128              # pointwise: hidden width of its shared MLPs
  grasp_offset: true                # pointwise: a per-object grasp logit shared by its points
  grasp_prior: none                 # none | category_scale: add the train-label prior logit
  grasp_prior_bins: 4               # category_scale: scale bins per category
  n_width_bins: 10
  max_width: 0.08                   # Panda opening (m)
  use_scale: true                   # false: the no-scale ablation
  scale_input: metres               # metres | normalised (divided by scale_reference)
  scale_reference: 0.3
  check_inputs: true                # refuse NaN/inf inputs (a device sync per batch on a GPU)

# torch optimiser, called with the parameters (REFERENCE 4: Adam, lr 1e-4)
optimizer:
  _target_: torch.optim.Adam
  lr: 1.0e-4
  weight_decay: 0.0

# LR schedule, called with the optimiser (REFERENCE 4: step decay); null: constant LR
scheduler:
  _target_: torch.optim.lr_scheduler.StepLR
  step_size: 100                    # in scheduler_interval units
  gamma: 0.5
scheduler_interval: epoch           # epoch | step

# scenegrasp.metrics.shape_grasp.ShapeGraspMetric (val/* and test/* metrics)
metrics:
  nn_radius: ${loss.nn_radius}      # label transfer radius, as in the loss
  gs_threshold: 0.5
