# The default scene set with 2.5 times the training scenes (500, 2,500 frames): the 200-scene set
# over-fits stage2_cpu (experiments/README.md, stage 2). Val and test are the default set's own frames (scenes
# are seeded per split and index), so results compare with runs on scenes=default.
# 12.5 min on 1 core: scenegrasp generate scenes scenes=large   # data/generated/scenes/large
defaults:
  - default
  - _self_
splits: {train: 500, val: 20, test: 40}
