"""Training data: datasets and Lightning datamodules over generated object sets and scenes.

``scenegrasp.data.shape_grasp``: stage 1, (instance, scale) grasp-label files of an object set.
Modules here import Lightning; import them directly (nothing is imported with the package).
"""
