"""Training tasks: ``train_shapegrasp`` (stage 1) behind ``scenegrasp train shapegrasp``.

The tasks are pure functions of a composed Hydra config (``conf/train_*.yaml``); modules here
import Lightning, so import them directly (nothing is imported with the package).
"""
