# The main job's scene set (scenegrasp pipeline): the demo set's camera and layouts (320x256,
# 3 views a scene), with 400 training scenes instead of 150 (the demo stage 2 over-fitted its 150)
# and 20 test scenes (60 frames) of the held-out instances.
defaults:
  - demo
  - _self_
splits: {train: 400, val: 6, test: 20}
