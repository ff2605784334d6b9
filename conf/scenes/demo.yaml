# The pipeline's scene set (scenegrasp pipeline): small and at 320x256, so both stages train in
# minutes on 2 CPU cores. Objects from the demo object set (scenegrasp generate objects
# objects=demo). NOCS CAMERA's field of view at half resolution (fx 577.5 / 2), padded to a
# multiple of 32 in height (256, not 240). The predictor resamples other cameras into it.
defaults:
  - default
  - _self_
splits: {train: 150, val: 6, test: 10}
config:
  frames_per_scene: 3
  intrinsics: {fx: 288.75, fy: 288.75, cx: 159.5, cy: 127.5, width: 320, height: 256}
  layout:
    n_objects: [2, 5]
