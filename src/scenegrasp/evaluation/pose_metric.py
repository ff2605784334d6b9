"""Moved to :mod:`scenegrasp.metrics.pose_metric`; its names stay importable here."""

from scenegrasp.metrics.pose_metric import *  # noqa: F403
from scenegrasp.metrics.pose_metric import __all__ as __all__
