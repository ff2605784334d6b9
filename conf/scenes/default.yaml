# The default synthetic scene set (CAMERA-like): scenes per split, which object-set split each
# draws its objects from, and how a scene is made (scenegrasp.scenes.synthesize.SceneConfig).
# Each scene is one layout seen from config.frames_per_scene camera poses.
splits:
  train: 200
  val: 20
  test: 40
object_splits: {train: train, val: val, test: test}   # test scenes hold held-out instances only

config:
  frames_per_scene: 5
  intrinsics:            # NOCS CAMERA (REAL: fx 591.0125, fy 590.16775, cx 322.525, cy 244.11084)
    fx: 577.5
    fy: 577.5
    cx: 319.5
    cy: 239.5
    width: 640
    height: 480
  layout:                # scenegrasp.scenes.layout.LayoutConfig
    n_objects: [2, 6]
    n_distractors: [0, 2]
    categories: null     # null: all six
    upright_probability: 0.85
    always_upright: [laptop, camera]
    placement_extent: [0.6, 0.45]
    table_size: [1.6, 1.1]
    min_gap: 0.005
    max_tries: 60
  camera:                # scenegrasp.scenes.layout.CameraSamplingConfig (NOCS REAL-like views)
    distance: [0.45, 1.0]
    elevation_deg: [25.0, 75.0]
    azimuth_deg: [0.0, 360.0]
    roll_deg: 5.0
    target_jitter: 0.05
  appearance:            # scenegrasp.scenes.appearance.AppearanceConfig
    shadows: true
    ambient: [0.15, 0.45]
    table_height: 0.75
  noise:                 # scenegrasp.scenes.noise.DepthNoiseConfig (Kinect-like; clean depth is kept)
    enabled: true
  grasps:                # scenegrasp.scenes.grasps.SceneGraspConfig
    enabled: true
    sdf_resolution: 40
    reach: 0.25
