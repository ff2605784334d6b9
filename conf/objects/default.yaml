# The procedural object set made by `scenegrasp generate objects`.
# Instances are split by instance (an instance is in exactly one split); instance ids are
# <category>_<split>_<index:04d>, seeds zlib.crc32("<base_seed>/<instance id>").
categories: [bottle, bowl, camera, can, laptop, mug]
instances:              # per category
  train: 50
  val: 5
  test: 5
scales_per_instance: 12           # REFERENCE 4: 10-20 metric scales per mesh
scale_distribution: stratified    # uniform | stratified | loguniform (categories.sample_scales)
base_seed: 0
distractors:            # NOCS class-0 clutter (synset folder "distractor"); meshes, labels
  train: 20             # only with label_distractors=true
  val: 4
  test: 4
# user meshes made into instances beside the procedural ones (objects/mesh_sources.py), e.g.
#   objects.meshes={root:my_meshes,layout:folders,up_axis:z}   layout: folders | csv | nocs
meshes: null
