"""Training data: datasets and Lightning datamodules over generated object sets and scenes.

``scenegrasp.data.shape_grasp``: stage 1, (instance, scale) grasp-label files of an object set.
``scenegrasp.data.scene_targets``: stage 2's per-frame targets (heatmap, stride-8 fields, ...).
``scenegrasp.data.scene_data``: stage 2, RGB-D frames of a NOCS-layout root with those targets.
Modules here import Lightning; import them directly (nothing is imported with the package).
"""
