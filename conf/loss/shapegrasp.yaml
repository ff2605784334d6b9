# The stage-1 loss: scenegrasp.losses.shape_grasp.ShapeGraspLossConfig (REFERENCE section 4).
#   L = lambda_shape * Chamfer + lambda_grasp * (gs * L_gs + width * L_gw + 6dof * L_6dof + baseline * L_b),
# the grasp part only for samples whose Chamfer distance is below theta_chamfer (gate).
lambda_shape: 0.8
lambda_grasp: 0.002          # 0.2e-2
lambda_gs: 1.0
lambda_width: 1.0
lambda_6dof: 10.0
lambda_baseline: 1.0         # 1 - cos(b, b*) on positives: the sign the keypoint term barely sees (0: the paper)
theta_chamfer: 0.0028        # squared-distance Chamfer, canonical units
gate: true                   # false: grasp terms from the first step (ablation)
nn_radius: 0.1               # label transfer radius, Euclidean, canonical units
top_k: null                  # null: L_gs is the BCE over all points; an int: of the top_k largest (the paper's 512)
pos_weight: null             # weight of the positive BCE term (null: 1)
d0: 0.1034                   # Panda base -> finger-pad centre (m)
max_width: ${model.model_config.max_width}
n_width_bins: ${model.model_config.n_width_bins}
width_bin_weights: null      # optional per-bin weights of the width CE
baseline_sign_invariant: false  # our labels carry b = -n: the sign is learnable (losses/shape_grasp.py)
gt_contact: gt               # gt | pred: where the GT grasp of the 6-DoF term sits
detach_contact: true
weight_6dof_by_gs: false
pairing: pred_to_gt          # pred_to_gt | gt_to_pred (public code)
check_inputs: true
