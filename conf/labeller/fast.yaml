# A cheap labeller for smoke tests and previews: fewer points, approaches and SDF voxels.
defaults:
  - default
  - _self_

n_points: 512
n_approaches: 8
sdf_resolution: 48
