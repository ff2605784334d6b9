# scenegrasp bench repair: break copies of the procedural objects the ways real meshes are broken
# (scenegrasp.objects.repair_bench), repair them, label them at the original's scale, and
# compare with the intact original: surface distance, volume, concavity, graspable fraction,
# per-point label agreement.
#
#   scenegrasp bench repair                                   # every category, breakage, method
#   scenegrasp bench repair categories=[mug] methods=[winding] labeller=fast
#
# Prints the per-method summary and the records; writes repair_summary.md, repair_cases.md,
# repair_cases.json, bench.json and config.yaml to the run folder.
defaults:
  - paths: default
  - labeller: fast
  - hydra: default
  - _self_

task_name: bench_repair

categories: [bottle, bowl, camera, can, laptop, mug]
breakages: [holes, open_top, parts, sheet, soup]
methods: [winding, manifold, meshfix]
seed: 0                  # the procedural instance, and the breakage's random draws
scale_quantile: 0.0      # the labelling scale: this far through the category's range (0: its smallest
                         # instances, which every category can still be grasped at)
remesh:                  # scenegrasp.objects.remesh.RemeshConfig (method is taken from methods)
  voxel: 0.0078125       # 1/128 of the bbox diagonal
  min_wall: 0.012
  manifold_resolution: 20000
  max_faces: 30000
