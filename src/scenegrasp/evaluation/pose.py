"""Moved to :mod:`scenegrasp.metrics.pose_map`; its names stay importable here."""

from scenegrasp.metrics.pose_map import *  # noqa: F403
from scenegrasp.metrics.pose_map import __all__ as __all__
