# The depth refinement of `scenegrasp predict` (and of `scenegrasp eval run_dir=...`): each
# object's decoded surface moved onto the observed depth by trimmed ICP
# (scenegrasp.inference.depth_refine.DepthRefineConfig; lengths in metres).
mode: translation        # none | translation | rigid
iterations: 10
max_distance: 0.03       # the pairing gate of the first iteration ...
min_distance: 0.01       # ... shrinking to this by the last
min_points: 30           # fewer pairs: the object keeps the network's pose
max_translation: 0.05    # a larger motion is not applied
max_rotation_deg: 20.0
stride: 2                # every stride-th pixel of the network's (virtual-camera) depth
