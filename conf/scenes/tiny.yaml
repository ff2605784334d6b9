# Tests and smoke runs: a handful of small frames from the `tiny` object preset.
defaults:
  - default
  - _self_
splits: {train: 2, val: 1, test: 1}
config:
  frames_per_scene: 2
  intrinsics: {fx: 144.4, fy: 144.4, cx: 79.5, cy: 59.5, width: 160, height: 120}
  layout:
    n_objects: [1, 3]
    n_distractors: [0, 0]
