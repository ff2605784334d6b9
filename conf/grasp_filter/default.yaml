# The grasp filter of `scenegrasp predict` (and of `scenegrasp eval run_dir=...` and
# predictions=stage1): grasps whose Panda hand, opened and swept back along its approach, would
# hit a back-projected depth point are dropped (scenegrasp.inference.grasp_filter; metres).
mode: depth              # none | depth
open_margin: 0.02        # the hand opens to width + this (the labeller's)
approach_backoff: 0.05   # the straight approach path checked (the labeller's)
tolerance: 0.002         # an observed point may lie this deep inside a box (depth noise)
stride: 2                # every stride-th depth pixel in u and v
voxel: 0.004             # one observed point per 4 mm cube (0: all)
